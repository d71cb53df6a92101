//! Builds fragflow's own RDKit bridge (src/chem) against the system RDKit (Debian's librdkit-dev),
//! and makes the binaries find libtorch at run time.
//!
//! `rdkit-sys` links the core RDKit libraries; this adds the ones the bridge needs on top. `torch-sys`
//! passes libtorch's rpath only to its own wrapper library, so the final binaries would not find
//! libtorch without the rpath emitted here.

use std::path::PathBuf;

fn main() {
    link_rdkit();
    link_libtorch();
}

/// An rpath to libtorch's lib directory (LIBTORCH, set by .cargo/config.toml); where the CUDA runtime
/// libraries are installed beside it, also link libtorch_cuda, which the linker would otherwise drop
/// because no symbol of it is referenced directly.
fn link_libtorch() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    let Some(root) = std::env::var_os("LIBTORCH") else {
        println!("cargo:warning=LIBTORCH is not set; run scripts/bootstrap.sh");
        return;
    };
    // The rpath keeps the path as given (the .libtorch symlink), so that re-installing libtorch
    // elsewhere only needs the link updated, not a rebuild.
    let root = PathBuf::from(root);
    let lib = root.join("lib");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    let site_packages = root
        .canonicalize()
        .ok()
        .and_then(|r| r.parent().map(PathBuf::from));
    let cuda_installed = site_packages.is_some_and(|site| site.join("nvidia/cublas").is_dir());
    if cuda_installed && lib.join("libtorch_cuda.so").is_file() {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
    }
}

fn link_rdkit() {
    let include_dirs = ["/usr/include/rdkit", "/usr/local/include/rdkit"];
    cxx_build::bridge("src/chem/ffi.rs")
        .file("src/chem/cpp/bridge.cc")
        .includes(include_dirs)
        .flag_if_supported("-std=c++17")
        .flag_if_supported("-Wno-unused-parameter")
        .flag_if_supported("-Wno-deprecated-declarations")
        .compile("fragflow-rdkit");

    for lib in [
        "MolDraw2D",
        "Depictor",
        "RDGeometryLib",
        "Fingerprints",
        "SmilesParse",
        "GraphMol",
        "DataStructs",
        "RDGeneral",
    ] {
        println!("cargo:rustc-link-lib=dylib=RDKit{lib}");
    }
    for path in [
        "src/chem/ffi.rs",
        "src/chem/cpp/bridge.cc",
        "src/chem/cpp/bridge.h",
    ] {
        println!("cargo:rerun-if-changed={path}");
    }
}
