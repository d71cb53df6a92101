//! Finding the proxy weights: given paths, the cached original, and the download (from a local server
//! on loopback standing in for the public location), with its checksum.

mod common;

use std::io::{Read, Write};
use std::net::TcpListener;
use std::path::Path;

use fragflow::reward::{
    install_weights, locate_weights, ProxyError, ProxySource, SehProxy, ORIGINAL_SHA256,
};

/// Serves `body` to the next `count` HTTP requests on a loopback port; returns the URL.
fn serve(body: Vec<u8>, count: usize) -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!(
        "http://{}/best_params.pkl.gz",
        listener.local_addr().unwrap()
    );
    std::thread::spawn(move || {
        for stream in listener.incoming().take(count) {
            let mut stream = stream.unwrap();
            let mut request = [0u8; 4096];
            let _ = stream.read(&mut request);
            let head = format!(
                "HTTP/1.1 200 OK\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                body.len()
            );
            stream.write_all(head.as_bytes()).unwrap();
            stream.write_all(&body).unwrap();
        }
    });
    url
}

#[test]
fn downloads_the_original_once_then_uses_the_cache() {
    let Some(dir) = common::proxy_dir() else {
        return;
    };
    let original = std::fs::read(dir.join("bengio2021flow_proxy.pkl.gz")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("proxy/best_params.pkl.gz");
    let url = serve(original, 1);
    let first = locate_weights(None, &cache, &url).unwrap();
    assert_eq!(first, ProxySource::Downloaded(cache.clone()));
    // The server answers only once: the second time must come from the cache.
    let second = locate_weights(None, &cache, &url).unwrap();
    assert_eq!(second, ProxySource::Cached(cache.clone()));
    SehProxy::load(second.path(), tch::Device::Cpu).unwrap();
}

#[test]
fn a_corrupt_download_is_refused_and_not_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("best_params.pkl.gz");
    let url = serve(b"not the weights".to_vec(), 1);
    let err = locate_weights(None, &cache, &url).unwrap_err();
    assert!(matches!(err, ProxyError::Checksum { .. }), "{err}");
    assert!(!cache.exists());
}

#[test]
fn offline_and_missing_files_say_what_to_pass() {
    let tmp = tempfile::tempdir().unwrap();
    // Nothing listens on this loopback port once the listener is dropped.
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let url = format!("http://127.0.0.1:{port}/best_params.pkl.gz");
    let err = locate_weights(None, &tmp.path().join("w.pkl.gz"), &url)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("--proxy PATH") && err.contains("FRAGFLOW_PROXY"),
        "{err}"
    );
    let err = locate_weights(
        Some(Path::new("/no/such/weights.safetensors")),
        tmp.path(),
        &url,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("/no/such/weights.safetensors") && err.contains("--proxy PATH"),
        "{err}"
    );
    let err = locate_weights(Some(tmp.path()), tmp.path(), &url).unwrap_err();
    assert!(
        matches!(err, ProxyError::NotFound { .. }),
        "an empty directory holds no weights"
    );
}

#[test]
fn a_directory_or_a_file_can_be_given() {
    let Some(dir) = common::proxy_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let unused = "http://127.0.0.1:1/never";
    let found = locate_weights(Some(&dir), tmp.path(), unused).unwrap();
    assert_eq!(found.path(), dir.join("bengio2021flow_proxy.safetensors"));
    let file = dir.join("bengio2021flow_proxy.pkl.gz");
    assert_eq!(
        locate_weights(Some(&file), tmp.path(), unused)
            .unwrap()
            .path(),
        file
    );
    let bad = tmp.path().join("weights.bin");
    std::fs::write(&bad, b"xx").unwrap();
    let err = SehProxy::load(&bad, tch::Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(err.contains(".safetensors"), "{err}");
}

/// `fragflow proxy install` and `POST /api/proxy`: either known file goes into the cache, where the
/// lookup then finds it without a download; anything else is refused and nothing is written.
#[test]
fn known_files_install_into_the_cache_and_others_are_refused() {
    let Some(dir) = common::proxy_dir() else {
        return;
    };
    let unreachable = "http://127.0.0.1:1/never";
    for name in [
        "bengio2021flow_proxy.pkl.gz",
        "bengio2021flow_proxy.safetensors",
    ] {
        let tmp = tempfile::tempdir().unwrap();
        let cache = tmp.path().join("proxy/best_params.pkl.gz");
        assert!(locate_weights(None, &cache, unreachable).is_err());
        let installed = install_weights(&std::fs::read(dir.join(name)).unwrap(), &cache).unwrap();
        assert!(matches!(installed, ProxySource::Installed(_)));
        let found = locate_weights(None, &cache, unreachable).unwrap();
        assert_eq!(found, ProxySource::Cached(installed.path().to_owned()));
        SehProxy::load(found.path(), tch::Device::Cpu).unwrap();
        let leftovers: Vec<_> = std::fs::read_dir(cache.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(leftovers.len(), 1, "{leftovers:?}");
    }
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("proxy/best_params.pkl.gz");
    let mut tampered = std::fs::read(dir.join("bengio2021flow_proxy.pkl.gz")).unwrap();
    tampered[100] ^= 1;
    for bytes in [b"not the weights".to_vec(), tampered] {
        let err = install_weights(&bytes, &cache).unwrap_err();
        assert!(
            matches!(err, ProxyError::UnknownFile { .. })
                && err.to_string().contains(ORIGINAL_SHA256),
            "{err}"
        );
    }
    assert!(!tmp.path().join("proxy").exists(), "nothing written");
}
