//! Builds fragflow's own RDKit bridge (src/chem) against the system RDKit (Debian's librdkit-dev),
//! and makes the binaries find libtorch at run time.
//!
//! It also embeds the commit the binary is built from (`FRAGFLOW_BUILD_COMMIT`), which studies record,
//! and names the font the plots embed (`FRAGFLOW_FONT_FILE`).
//!
//! `rdkit-sys` links the core RDKit libraries; this adds the ones the bridge needs on top. `torch-sys`
//! passes libtorch's rpath only to its own wrapper library, so the final binaries would not find
//! libtorch without the rpath emitted here.

use std::path::{Path, PathBuf};
use std::process::Command;

fn main() {
    check_web_libraries();
    link_rdkit();
    link_libtorch();
    link_mujoco();
    embed_commit();
    find_font();
}

/// FRAGFLOW_FONT_FILE: the TrueType font the report plots embed (`study::plots`), DejaVu Sans from
/// Debian's fonts-dejavu-core unless FRAGFLOW_FONT names another. Embedded, a report draws the same
/// on any machine, with no font or fontconfig installed where it runs.
fn find_font() {
    const DEBIAN: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
    println!("cargo:rerun-if-env-changed=FRAGFLOW_FONT");
    let font = std::env::var("FRAGFLOW_FONT").unwrap_or_else(|_| DEBIAN.to_owned());
    if !Path::new(&font).is_file() {
        panic!(
            "no font file at {font}: install Debian's fonts-dejavu-core (scripts/bootstrap.sh \
             does), or set FRAGFLOW_FONT to a TrueType file"
        );
    }
    println!("cargo:rerun-if-changed={font}");
    println!("cargo:rustc-env=FRAGFLOW_FONT_FILE={font}");
}

/// The dashboard's libraries (web/package.json) are embedded into the binary: without them the
/// build would fail on a missing include with no hint of the fix.
fn check_web_libraries() {
    for file in [
        "web/node_modules/uplot/dist/uPlot.iife.min.js",
        "web/node_modules/uplot/dist/uPlot.min.css",
    ] {
        println!("cargo:rerun-if-changed={file}");
        if !Path::new(file).is_file() {
            panic!(
                "{file} is missing: the dashboard's libraries are installed from the npm registry \
                 by scripts/bootstrap.sh (or `npm ci --prefix web`)"
            );
        }
    }
    println!("cargo:rerun-if-changed=web/package-lock.json");
}

/// FRAGFLOW_BUILD_COMMIT: the commit of the checkout the binary is built from, "-dirty" when its
/// tracked files differ from it, "unknown" outside git. Asking git at run time instead would name
/// whatever the checkout holds then, not the code that is running. The script reruns when the code
/// or the checkout's HEAD, branch or index changes.
fn embed_commit() {
    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
    };
    for path in [
        "src",
        "web/pages",
        "data",
        "migrations",
        "Cargo.toml",
        "Cargo.lock",
        "build.rs",
    ] {
        println!("cargo:rerun-if-changed={path}");
    }
    let branch = git(&["symbolic-ref", "-q", "HEAD"]);
    let watched = ["HEAD", "index", "packed-refs"]
        .into_iter()
        .map(str::to_owned)
        .chain(branch);
    for name in watched {
        // A path that does not exist would make cargo rerun the script on every build.
        if let Some(path) =
            git(&["rev-parse", "--git-path", &name]).filter(|p| Path::new(p).exists())
        {
            println!("cargo:rerun-if-changed={path}");
        }
    }
    let commit = match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(hash) => {
            // Without optional locks, status does not refresh the index, which would make the
            // next build rerun this script.
            let dirty = git(&[
                "--no-optional-locks",
                "status",
                "--porcelain",
                "--untracked-files=no",
            ])
            .is_some_and(|s| !s.is_empty());
            if dirty {
                format!("{hash}-dirty")
            } else {
                hash
            }
        }
        None => "unknown".into(),
    };
    println!("cargo:rustc-env=FRAGFLOW_BUILD_COMMIT={commit}");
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

/// crates/dmc links MuJoCo's library from the wheel in the user's cache; like torch-sys it can pass
/// the rpath only to its own targets, so this package's binaries get it here.
fn link_mujoco() {
    if let Some(dir) = std::env::var_os("DEP_MUJOCO_LIB_DIR") {
        println!(
            "cargo:rustc-link-arg=-Wl,-rpath,{}",
            PathBuf::from(dir).display()
        );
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
        "Descriptors",
        "ChemTransforms",
        "SubstructMatch",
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
