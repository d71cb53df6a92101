//! Compiles the field-access shim (src/shim.c) against the headers of the MuJoCo that
//! scripts/bootstrap.sh installs from the Python package registry, and links libmujoco.
//!
//! `FRAGFLOW_MUJOCO_SITE` names the folder the `mujoco`, `mujoco-core` and `dm-control` wheels were
//! installed into (.cargo/config.toml points it at the checkout's `.mujoco` link). The wheel ships
//! only the versioned `libmujoco.so.4.0.1`, so a `libmujoco.so` link in OUT_DIR gives the linker a
//! name to find; the binaries find the library at run time through an rpath, which this crate's own
//! tests get here and dependent packages read from `DEP_MUJOCO_LIB_DIR` (`links = "mujoco"`).

use std::path::{Path, PathBuf};

const LIBRARY: &str = "libmujoco.so.4.0.1";

fn main() {
    println!("cargo:rerun-if-env-changed=FRAGFLOW_MUJOCO_SITE");
    println!("cargo:rerun-if-changed=src/shim.c");
    let site = std::env::var_os("FRAGFLOW_MUJOCO_SITE")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../../.mujoco"));
    // The rpath keeps the path as given (the .mujoco link), as the root build does for libtorch.
    let resolved = site.canonicalize().unwrap_or_else(|_| {
        panic!(
            "MuJoCo is missing at {} (FRAGFLOW_MUJOCO_SITE): scripts/bootstrap.sh installs the \
             mujoco 4.0.1 and dm-control 1.0.52 wheels into the user's cache and links them there",
            site.display()
        )
    });
    let mujoco = site.join("mujoco");
    let library = resolved.join("mujoco").join(LIBRARY);
    assert!(
        library.is_file(),
        "{} is missing: re-run scripts/bootstrap.sh",
        library.display()
    );

    cc::Build::new()
        .file("src/shim.c")
        .include(resolved.join("mujoco").join("include"))
        .warnings(true)
        .compile("fragflow_dmc_shim");

    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let link = out.join("libmujoco.so");
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(&library, &link).expect("link libmujoco.so in OUT_DIR");
    println!("cargo:rustc-link-search=native={}", out.display());
    println!("cargo:rustc-link-lib=dylib=mujoco");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", mujoco.display());
    println!("cargo:lib_dir={}", mujoco.display());
    let suite = resolved.join("dm_control").join("suite");
    assert!(
        Path::new(&suite).join("cartpole.xml").is_file(),
        "dm_control's task files are missing at {}: re-run scripts/bootstrap.sh",
        suite.display()
    );
    println!(
        "cargo:rustc-env=FRAGFLOW_DMC_SUITE_DEFAULT={}",
        suite.display()
    );
}
