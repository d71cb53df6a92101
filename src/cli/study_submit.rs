//! `fragflow study --submit URL`: a study's runs into a service's queue (its workers execute them,
//! resuming any whose worker dies), followed with a progress bar; then the study's data (study.json
//! and each run's config, metrics and summary) and report into --out, where `fragflow report`
//! works as on a study run here.

use std::path::Path;
use std::time::Duration;

use anyhow::{bail, Context};
use serde_json::Value;

/// How often the service is asked how the study stands.
const POLL: Duration = Duration::from_secs(2);

/// A client of one service: its base URL and bearer token.
struct Service {
    base: String,
    token: Option<String>,
    agent: ureq::Agent,
}

impl Service {
    fn new(url: &str, token: Option<String>) -> anyhow::Result<Self> {
        let parsed = url::Url::parse(url).with_context(|| {
            format!("--submit {url}: expected the service's URL, http://HOST:PORT")
        })?;
        anyhow::ensure!(
            matches!(parsed.scheme(), "http" | "https"),
            "--submit {url}: expected an http:// or https:// URL"
        );
        Ok(Service {
            base: url.trim_end_matches('/').to_owned(),
            token,
            agent: ureq::AgentBuilder::new()
                .timeout(Duration::from_secs(120))
                .build(),
        })
    }

    fn request(&self, method: &str, path: &str) -> ureq::Request {
        let request = self.agent.request(method, &format!("{}{path}", self.base));
        match &self.token {
            Some(token) => request.set("Authorization", &format!("Bearer {token}")),
            None => request,
        }
    }

    /// The response, or the service's own explanation of a refusal (`{error, detail}`).
    fn call(&self, request: ureq::Request, body: Option<&Value>) -> anyhow::Result<ureq::Response> {
        let result = match body {
            Some(body) => request
                .set("Content-Type", "application/json")
                .send_string(&body.to_string()),
            None => request.call(),
        };
        match result {
            Ok(response) => Ok(response),
            Err(ureq::Error::Status(code, response)) => {
                let text = response.into_string().unwrap_or_default();
                let detail = serde_json::from_str::<Value>(&text)
                    .ok()
                    .and_then(|v| v["detail"].as_str().map(str::to_owned))
                    .unwrap_or(text);
                bail!("{} answered {code}: {detail}", self.base)
            }
            Err(e) => Err(e).with_context(|| format!("reaching {}", self.base)),
        }
    }

    fn json(&self, method: &str, path: &str, body: Option<&Value>) -> anyhow::Result<Value> {
        let response = self.call(self.request(method, path), body)?;
        Ok(serde_json::from_str(&response.into_string()?)?)
    }
}

/// Submits the study file's text, follows its runs to the end, and brings its data into `out`.
pub fn submit(url: &str, token: Option<String>, toml: &str, out: &Path) -> anyhow::Result<()> {
    let service = Service::new(url, token)?;
    let created = service.json(
        "POST",
        "/api/studies",
        Some(&serde_json::json!({ "toml": toml })),
    )?;
    let id = created["id"]
        .as_i64()
        .context("the service's answer has no study id")?;
    let name = created["name"].as_str().unwrap_or("study").to_owned();
    let total: u64 = runs(&created)
        .iter()
        .map(|r| r["steps"].as_u64().unwrap_or(0))
        .sum();
    eprintln!(
        "submitted study {name} to {url} as study {id} ({} runs); the service's workers execute it \
         (Ctrl-C stops following, not the study)",
        runs(&created).len()
    );
    let bar = super::output::progress_bar(total, "steps");
    let view = loop {
        let view = service.json("GET", &format!("/api/studies/{id}"), None)?;
        let runs = runs(&view);
        bar.set_position(runs.iter().map(|r| r["step"].as_u64().unwrap_or(0)).sum());
        let status = |r: &Value| r["status"].as_str().unwrap_or("").to_owned();
        let at_rest = runs
            .iter()
            .all(|r| matches!(status(r).as_str(), "finished" | "failed" | "stopped"));
        bar.set_message(format!(
            "{} running, {} finished",
            runs.iter().filter(|r| status(r) == "running").count(),
            runs.iter().filter(|r| status(r) == "finished").count()
        ));
        if at_rest {
            break view;
        }
        std::thread::sleep(POLL);
    };
    bar.finish_and_clear();
    let response = service.call(
        service.request("GET", &format!("/api/studies/{id}/report.tar.gz")),
        None,
    )?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    unpack_report(response.into_reader(), out)?;
    let failed: Vec<String> = runs(&view)
        .into_iter()
        .filter(|r| r["status"] != "finished")
        .filter_map(|r| r["name"].as_str().map(str::to_owned))
        .collect();
    if !failed.is_empty() {
        bail!(
            "runs did not finish: {}; GET {url}/api/runs?study={id} says why (their data so far \
             is in {})",
            failed.join(", "),
            out.display()
        );
    }
    eprintln!(
        "study {name} finished; its data and report are in {}; regenerate the report with: \
         fragflow report {}",
        out.display(),
        out.display()
    );
    Ok(())
}

fn runs(view: &Value) -> Vec<Value> {
    view["runs"].as_array().cloned().unwrap_or_default()
}

/// The report archive (`<name>-report/...`) into `out`, without its top directory; nothing is
/// written outside `out` (tar's unpack refuses `..` and absolute paths).
fn unpack_report(archive: impl std::io::Read, out: &Path) -> anyhow::Result<()> {
    let mut tar = tar::Archive::new(flate2::read::GzDecoder::new(archive));
    for entry in tar.entries().context("reading the report archive")? {
        let mut entry = entry.context("reading the report archive")?;
        let path = entry.path()?.into_owned();
        let inner: std::path::PathBuf = path.components().skip(1).collect();
        if inner.as_os_str().is_empty() {
            continue;
        }
        anyhow::ensure!(
            inner
                .components()
                .all(|c| matches!(c, std::path::Component::Normal(_))),
            "the report archive holds an unexpected path {}",
            path.display()
        );
        let target = out.join(&inner);
        if let Some(parent) = target.parent() {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("creating {}", parent.display()))?;
        }
        entry
            .unpack(&target)
            .with_context(|| format!("writing {}", target.display()))?;
    }
    Ok(())
}
