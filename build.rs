//! Builds fragflow's own RDKit bridge (src/chem) against the system RDKit (Debian's librdkit-dev).
//! `rdkit-sys` links the core RDKit libraries; this adds the ones the bridge needs on top.

fn main() {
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
