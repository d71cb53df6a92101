//! Where the sEH proxy weights come from: a file given by the user (`--proxy` or `FRAGFLOW_PROXY`),
//! either the safetensors conversion or the original `best_params.pkl.gz`; else the user's cache,
//! holding the original file as published by Bengio et al. (downloaded once, checked by SHA-256) or
//! either known file installed by hand (`fragflow proxy install`, `POST /api/proxy`) on a machine
//! that cannot reach the download.

use std::io::Read;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};
use tch::Tensor;

use super::{read_array_list, ProxyError};

/// The names and shapes of the 18 tensors the proxy uses (PyTorch names of the reference's MPNNet).
pub const PARAMETERS: [(&str, &[i64]); 18] = [
    ("lin0.weight", &[64, 71]),
    ("lin0.bias", &[64]),
    ("conv.lin.weight", &[64, 64]),
    ("conv.bias", &[64]),
    ("conv.nn.0.weight", &[128, 4]),
    ("conv.nn.0.bias", &[128]),
    ("conv.nn.2.weight", &[4096, 128]),
    ("conv.nn.2.bias", &[4096]),
    ("gru.weight_ih_l0", &[192, 64]),
    ("gru.weight_hh_l0", &[192, 64]),
    ("gru.bias_ih_l0", &[192]),
    ("gru.bias_hh_l0", &[192]),
    ("set2set.lstm.weight_ih_l0", &[256, 128]),
    ("set2set.lstm.weight_hh_l0", &[256, 64]),
    ("set2set.lstm.bias_ih_l0", &[256]),
    ("set2set.lstm.bias_hh_l0", &[256]),
    ("lin3.weight", &[1, 128]),
    ("lin3.bias", &[1]),
];

/// Where the authors of Bengio et al. 2021 publish the trained proxy (GFNOrg/gflownet).
pub const ORIGINAL_URL: &str =
    "https://github.com/GFNOrg/gflownet/raw/master/mols/data/pretrained_proxy/best_params.pkl.gz";
/// SHA-256 of the original `best_params.pkl.gz`.
pub const ORIGINAL_SHA256: &str =
    "f76ab480b62e23dda04fd45fefe0e7ae2374b3f8c3f18fb7e00651cad05b9e1f";
/// SHA-256 of `bengio2021flow_proxy.safetensors`, the 18 tensors of the original file converted
/// unchanged (its sidecar `bengio2021flow_proxy.json` lists both checksums).
pub const CONVERSION_SHA256: &str =
    "84a2130c10d6dc0ee55aa03de579053bce7baadec224bc31f2379dd0e5f1daf2";
/// The file name of the conversion in the cache, beside the original's.
const CONVERSION_NAME: &str = "bengio2021flow_proxy.safetensors";
/// Largest download accepted (the real file is about 2.3 MB).
const MAX_DOWNLOAD_BYTES: u64 = 64 << 20;

/// The pickle index of each proxy parameter in the original file (seh-proxy.md §5).
const PICKLE_INDEX: [usize; 18] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 16, 17, 18, 19, 20, 21];

/// How the weights were found, for messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ProxySource {
    Given(PathBuf),
    Cached(PathBuf),
    Downloaded(PathBuf),
    Installed(PathBuf),
}

impl ProxySource {
    pub fn path(&self) -> &Path {
        match self {
            ProxySource::Given(p)
            | ProxySource::Cached(p)
            | ProxySource::Downloaded(p)
            | ProxySource::Installed(p) => p,
        }
    }
}

/// `$XDG_CACHE_HOME/fragflow/proxy/best_params.pkl.gz` (or under `~/.cache`).
pub fn default_cache_path() -> PathBuf {
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir);
    cache.join("fragflow/proxy/best_params.pkl.gz")
}

/// Finds the weights: `given` (a file, or a directory holding `bengio2021flow_proxy.safetensors` or a
/// `.pkl.gz`); else the cached original; else downloads the original from `url` into `cache`.
pub fn locate_weights(
    given: Option<&Path>,
    cache: &Path,
    url: &str,
) -> Result<ProxySource, ProxyError> {
    if let Some(path) = given {
        let file = if path.is_dir() {
            [
                "bengio2021flow_proxy.safetensors",
                "best_params.pkl.gz",
                "bengio2021flow_proxy.pkl.gz",
            ]
            .iter()
            .map(|name| path.join(name))
            .find(|p| p.is_file())
            .ok_or_else(|| ProxyError::NotFound {
                path: path.to_owned(),
            })?
        } else if path.is_file() {
            path.to_owned()
        } else {
            return Err(ProxyError::NotFound {
                path: path.to_owned(),
            });
        };
        return Ok(ProxySource::Given(file));
    }
    for (path, sha256) in [
        (cache.to_owned(), ORIGINAL_SHA256),
        (cache.with_file_name(CONVERSION_NAME), CONVERSION_SHA256),
    ] {
        if path.is_file() && sha256_of(&path).is_ok_and(|h| h == sha256) {
            return Ok(ProxySource::Cached(path));
        }
    }
    download(url, cache)?;
    Ok(ProxySource::Downloaded(cache.to_owned()))
}

/// Installs weights received some other way (copied from another machine, uploaded) into the cache
/// where [`locate_weights`] finds them, `cache` being the original's path there: the bytes must be
/// the original `best_params.pkl.gz` or its safetensors conversion, byte for byte (SHA-256), and
/// must read as the proxy's 18 tensors. Written beside and renamed into place.
pub fn install_weights(bytes: &[u8], cache: &Path) -> Result<ProxySource, ProxyError> {
    let actual = hex(&Sha256::digest(bytes));
    let dest = if actual == ORIGINAL_SHA256 {
        cache.to_owned()
    } else if actual == CONVERSION_SHA256 {
        cache.with_file_name(CONVERSION_NAME)
    } else {
        return Err(ProxyError::UnknownFile { actual });
    };
    let failed = |reason: String| ProxyError::Install {
        path: dest.clone(),
        reason,
    };
    let dir = dest.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| failed(e.to_string()))?;
    // The partial file keeps the final name's extensions, which `read_weights` goes by.
    let partial = dir.join(format!(
        "partial.{}",
        dest.file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
    ));
    std::fs::write(&partial, bytes).map_err(|e| failed(e.to_string()))?;
    if let Err(e) = read_weights(&partial) {
        let _ = std::fs::remove_file(&partial);
        return Err(failed(e.to_string()));
    }
    std::fs::rename(&partial, &dest).map_err(|e| failed(e.to_string()))?;
    Ok(ProxySource::Installed(dest))
}

/// Why a download failed, in words and once: ureq's own message repeats the URL (which the error
/// names already) and speaks of DNS.
fn describe(e: &ureq::Error) -> String {
    match e {
        ureq::Error::Status(code, _) => format!("the server answered HTTP {code}"),
        ureq::Error::Transport(t) => match t.kind() {
            ureq::ErrorKind::Dns => "this machine cannot look up the host (no network?)".into(),
            ureq::ErrorKind::ConnectionFailed => "this machine cannot connect to the host".into(),
            ureq::ErrorKind::Io => "the connection broke off".into(),
            kind => kind.to_string(),
        },
    }
}

fn download(url: &str, dest: &Path) -> Result<(), ProxyError> {
    let failed = |reason: String| ProxyError::Download {
        url: url.to_owned(),
        reason,
    };
    let response = ureq::get(url)
        .timeout(std::time::Duration::from_secs(60))
        .call()
        .map_err(|e| failed(describe(&e)))?;
    let mut bytes = Vec::new();
    response
        .into_reader()
        .take(MAX_DOWNLOAD_BYTES)
        .read_to_end(&mut bytes)
        .map_err(|e| failed(e.to_string()))?;
    let actual = hex(&Sha256::digest(&bytes));
    if actual != ORIGINAL_SHA256 {
        return Err(ProxyError::Checksum {
            expected: ORIGINAL_SHA256.to_owned(),
            actual,
        });
    }
    let dir = dest.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| failed(format!("creating {}: {e}", dir.display())))?;
    // Write beside, then rename: a killed download never leaves a partial file under the final name.
    let partial = dest.with_extension("partial");
    std::fs::write(&partial, &bytes)
        .and_then(|()| std::fs::rename(&partial, dest))
        .map_err(|e| failed(format!("writing {}: {e}", dest.display())))
}

fn sha256_of(path: &Path) -> std::io::Result<String> {
    Ok(hex(&Sha256::digest(std::fs::read(path)?)))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Reads the 18 proxy tensors from a safetensors file or from the original pickle (`.pkl`, `.pkl.gz`).
pub fn read_weights(path: &Path) -> Result<Vec<(String, Tensor)>, ProxyError> {
    let read_error = |reason: String| ProxyError::Read {
        path: path.to_owned(),
        reason,
    };
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or_default();
    if name.ends_with(".safetensors") {
        return Tensor::read_safetensors(path).map_err(|e| read_error(e.to_string()));
    }
    if !(name.ends_with(".pkl.gz") || name.ends_with(".pkl")) {
        return Err(read_error(
            "expected a .safetensors file or the original .pkl.gz".into(),
        ));
    }
    let raw = std::fs::read(path).map_err(|e| read_error(e.to_string()))?;
    let bytes = if name.ends_with(".gz") {
        let mut out = Vec::new();
        flate2::read::GzDecoder::new(raw.as_slice())
            .read_to_end(&mut out)
            .map_err(|e| read_error(format!("gunzip: {e}")))?;
        out
    } else {
        raw
    };
    let arrays = read_array_list(&bytes).map_err(read_error)?;
    if arrays.len() != 22 {
        return Err(read_error(format!(
            "{} arrays, expected the original 22",
            arrays.len()
        )));
    }
    Ok(PARAMETERS
        .iter()
        .zip(PICKLE_INDEX)
        .map(|(&(name, _), i)| {
            let a = &arrays[i];
            let shape: Vec<i64> = a.shape.iter().map(|&d| d as i64).collect();
            (
                name.to_owned(),
                Tensor::from_slice(&a.data).view(shape.as_slice()),
            )
        })
        .collect())
}
