//! Flushing subnormal floats to zero on the calling thread, as `torch.set_flush_denormal(True)`.
//!
//! Why: once training drives logits far apart (PCL at small α has losses of 10⁴–10⁵), the softmax
//! and its backward pass produce subnormal floats (|x| < 1.2e-38), which x86 CPUs process in
//! microcode, dozens of times slower (README, Measured). Values that small are 0 for every purpose here.
//! The setting is per thread (the MXCSR register), so each thread that runs the network sets it.

/// Sets flush-to-zero and denormals-are-zero for SSE / AVX arithmetic on this thread. A no-op on
/// other architectures.
pub fn flush_denormals() {
    #[cfg(target_arch = "x86_64")]
    {
        /// MXCSR bits: FTZ (bit 15) flushes subnormal results, DAZ (bit 6) subnormal inputs.
        const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);
        let mut csr: u32 = 0;
        // SAFETY: stmxcsr / ldmxcsr read and write the calling thread's SSE control register through
        // a pointer to a local u32; setting FTZ and DAZ changes only how subnormals are rounded.
        unsafe {
            core::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack));
            csr |= FTZ_DAZ;
            core::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn subnormal_results_become_zero() {
        // Run on a fresh thread: the setting must not leak into other tests.
        std::thread::spawn(|| {
            let tiny = std::hint::black_box(1e-30f32);
            assert!((tiny * 1e-10).is_subnormal());
            flush_denormals();
            assert_eq!(std::hint::black_box(tiny) * 1e-10, 0.0);
            let t = tch::Tensor::from_slice(&[1e-30f32]) * 1e-10;
            assert_eq!(t.double_value(&[0]), 0.0);
        })
        .join()
        .unwrap();
    }
}
