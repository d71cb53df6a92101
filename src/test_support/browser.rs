//! Headless Chromium driven through Debian's chromedriver, for the dashboard's tests and
//! `fragflow bench dashboard`: one way to start the driver and open a session.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Where Debian's chromium-driver package puts chromedriver.
pub const DEBIAN_CHROMEDRIVER: [&str; 2] =
    ["/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver"];

/// Why no browser session could be had.
#[derive(Debug, thiserror::Error)]
pub enum BrowserError {
    #[error("starting {path}: {source}")]
    Start {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("chromedriver opened no Chromium session in {seconds} s: {detail}")]
    NoSession { seconds: u64, detail: String },
}

/// Debian's chromedriver, where it is installed.
pub fn find_chromedriver() -> Option<PathBuf> {
    DEBIAN_CHROMEDRIVER
        .iter()
        .map(PathBuf::from)
        .find(|p| p.is_file())
}

/// A chromedriver process on a free port of 127.0.0.1, stopped when dropped.
pub struct Chromedriver {
    child: Child,
    port: u16,
}

impl Chromedriver {
    pub fn start(exe: &Path) -> Result<Chromedriver, BrowserError> {
        let error = |source| BrowserError::Start {
            path: exe.to_owned(),
            source,
        };
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map_err(error)?
            .port();
        let child = Command::new(exe)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(error)?;
        Ok(Chromedriver { child, port })
    }

    /// A new headless Chromium session (its own profile, so its cache starts empty), with the
    /// browser console's log kept; retried for `patience` while chromedriver starts.
    pub async fn session(&self, patience: Duration) -> Result<fantoccini::Client, BrowserError> {
        // Two TLS back ends are compiled in (ureq's and fantoccini's); chromedriver is plain HTTP.
        let _ = rustls::crypto::aws_lc_rs::default_provider().install_default();
        let capabilities: serde_json::Map<String, serde_json::Value> =
            serde_json::from_value(serde_json::json!({
                "goog:loggingPrefs": {"browser": "ALL"},
                "goog:chromeOptions": {
                    "args": ["--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                        "--window-size=1200,1400", "--disable-background-networking",
                        "--disable-component-update", "--disable-sync", "--no-first-run"],
                    "binary": "/usr/bin/chromium"
                }
            }))
            .expect("the capabilities are a JSON object");
        let start = Instant::now();
        loop {
            let mut builder =
                fantoccini::ClientBuilder::rustls().map_err(|e| BrowserError::NoSession {
                    seconds: 0,
                    detail: e.to_string(),
                })?;
            match builder
                .capabilities(capabilities.clone())
                .connect(&format!("http://127.0.0.1:{}", self.port))
                .await
            {
                Ok(client) => return Ok(client),
                Err(_) if start.elapsed() < patience => {
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
                Err(e) => {
                    return Err(BrowserError::NoSession {
                        seconds: patience.as_secs(),
                        detail: e.to_string(),
                    })
                }
            }
        }
    }

    pub fn port(&self) -> u16 {
        self.port
    }
}

impl Drop for Chromedriver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
