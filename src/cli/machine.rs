//! What a study records of the machine an invocation ran on: enough to tell two machines apart
//! whose float32 rounding may differ. Virtual machines often report only a family name ("AMD
//! EPYC"), which covers several generations whose BLAS kernels sum in different orders, so the
//! description adds the CPU's family, model and stepping and its widest vector instructions.

/// "CPU model (family F model M stepping S, VECTOR), N cores, M GiB": from /proc (Linux), what is
/// known elsewhere.
pub fn describe() -> String {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let memory = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| field(&t, "MemTotal").and_then(|v| v.split_whitespace().next()?.parse().ok()))
        .map_or(String::new(), |kb: f64| {
            format!(", {:.0} GiB", kb / 1048576.0)
        });
    format!("{}, {cores} cores{memory}", cpu(&cpuinfo))
}

/// The CPU's name with its identification, from the first processor of a /proc/cpuinfo.
fn cpu(cpuinfo: &str) -> String {
    let vector = vector_extension(cpuinfo);
    let name = field(cpuinfo, "model name").unwrap_or("unknown CPU");
    let id = match (
        field(cpuinfo, "cpu family"),
        field(cpuinfo, "model"),
        field(cpuinfo, "stepping"),
    ) {
        (Some(f), Some(m), Some(s)) => Some(format!("family {f} model {m} stepping {s}")),
        _ => None,
    };
    let details: Vec<String> = id.into_iter().chain(vector.map(String::from)).collect();
    if details.is_empty() {
        name.to_owned()
    } else {
        format!("{name} ({})", details.join(", "))
    }
}

/// The value of the first line `key : value` whose key is exactly `key`.
fn field<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines().find_map(|l| {
        let (k, v) = l.split_once(':')?;
        (k.trim() == key).then(|| v.trim())
    })
}

/// The widest vector instructions in a /proc/cpuinfo's flags, the ones libtorch's kernels
/// dispatch on.
fn vector_extension(cpuinfo: &str) -> Option<&'static str> {
    let flags: Vec<&str> = field(cpuinfo, "flags")?.split_whitespace().collect();
    let has = |f: &str| flags.contains(&f);
    if has("amx_tile") {
        Some("AVX-512 with AMX")
    } else if has("avx512f") {
        Some("AVX-512")
    } else if has("avx2") {
        Some("AVX2")
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPYC: &str =
        "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 1\n\
                        model name\t: AMD EPYC\nstepping\t: 1\nflags\t\t: fpu sse2 avx avx2 fma\n\n\
                        processor\t: 1\ncpu family\t: 25\n";

    #[test]
    fn the_cpu_is_named_with_its_family_model_and_stepping() {
        assert_eq!(cpu(EPYC), "AMD EPYC (family 25 model 1 stepping 1, AVX2)");
        // "model" is not mistaken for "model name", nor the reverse.
        assert_eq!(field(EPYC, "model"), Some("1"));
        assert_eq!(field(EPYC, "model name"), Some("AMD EPYC"));
    }

    #[test]
    fn what_is_not_known_is_left_out() {
        assert_eq!(cpu("model name : Some CPU\n"), "Some CPU");
        assert_eq!(cpu("flags : sse2 avx2\n"), "unknown CPU (AVX2)");
    }

    #[test]
    fn the_widest_vector_extension_is_named() {
        let with = |flags: &str| vector_extension(&format!("flags\t: {flags}\n"));
        assert_eq!(
            with("avx2 avx512f avx512bw amx_bf16 amx_tile"),
            Some("AVX-512 with AMX")
        );
        assert_eq!(with("avx2 avx512f"), Some("AVX-512"));
        assert_eq!(with("sse2 avx avx2"), Some("AVX2"));
        // A flag is a whole word: avx512_vnni alone is not AVX-512 Foundation.
        assert_eq!(with("avx avx512_vnni"), None);
    }

    #[test]
    fn this_machine_is_described_by_its_cpuinfo() {
        let Ok(cpuinfo) = std::fs::read_to_string("/proc/cpuinfo") else {
            return; // not Linux: nothing to compare with
        };
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let d = describe();
        assert!(d.starts_with(&cpu(&cpuinfo)), "{d}");
        assert!(d.contains(&format!(", {cores} cores")), "{d}");
    }
}
