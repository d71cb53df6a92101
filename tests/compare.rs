//! The dashboard's figures are `fragflow report`'s: the committed paper-sEH study imported into a
//! service's database (`fragflow import`, from its runs' metrics and summaries) gives, over
//! `/api/compare`, the report's groups, curves and final numbers exactly.

mod common;

use std::path::Path;
use std::process::Command;

use fragflow::study::report::{band, band_against, MetricsRow, XAxis};
use fragflow::study::Report;

const STUDY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/results/paper-sEH");

async fn get(server: &common::Server, path: &str) -> serde_json::Value {
    let r = reqwest::get(server.url(path)).await.unwrap();
    assert_eq!(r.status(), 200, "{path}");
    r.json().await.unwrap()
}

fn urlencode(text: &str) -> String {
    serde_urlencoded::to_string([("", text)]).unwrap()[1..].to_owned()
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[tokio::test]
async fn an_imported_study_shows_the_reports_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let import = Command::new(env!("CARGO_BIN_EXE_fragflow"))
        .arg("import")
        .arg(STUDY)
        .arg("--db")
        .arg(common::database(dir.path()))
        .arg("--data-dir")
        .arg(dir.path().join("data"))
        .output()
        .unwrap();
    assert!(import.status.success(), "{import:?}");
    // Importing twice is refused, and adds nothing.
    let again = Command::new(env!("CARGO_BIN_EXE_fragflow"))
        .arg("import")
        .arg(STUDY)
        .arg("--db")
        .arg(common::database(dir.path()))
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("in the database already"));

    let server = common::Server::spawn(common::Server::command_without_weights(dir.path()));
    let report = Report::load(Path::new(STUDY)).unwrap();
    let runs = get(&server, "/api/runs").await;
    let name_of = |id: i64| -> String {
        runs.as_array()
            .unwrap()
            .iter()
            .find(|r| r["id"] == id)
            .unwrap()["name"]
            .as_str()
            .unwrap()
            .to_owned()
    };
    assert_eq!(runs.as_array().unwrap().len(), 9);

    // The same groups, named as the study names them.
    let compare = get(
        &server,
        "/api/compare?metrics=reward_median,modes&smooth=10",
    )
    .await;
    let groups = compare["groups"].as_array().unwrap();
    let names: Vec<&str> = groups.iter().map(|g| g["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["tb", "pcl", "decoupled-pcl"]);
    let study_groups = report.groups();
    for (g, study) in groups.iter().zip(&study_groups) {
        let members: Vec<String> = g["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|id| name_of(id.as_i64().unwrap()))
            .collect();
        let study_members: Vec<&str> = study.runs.iter().map(|r| r.run.name.as_str()).collect();
        assert_eq!(members, study_members);
    }

    // The curves: the report's band (IQM, quartiles; median reward smoothed over 10 steps, modes
    // ≥ 0.875 unsmoothed, as its figures), point for point where the dashboard keeps one (400 of
    // 1500 steps).
    let median: fn(&MetricsRow) -> f64 = |m| m.reward_median;
    let modes: fn(&MetricsRow) -> f64 = |m| m.modes_0875 as f64;
    for (chart, value) in [(0, median), (1, modes)] {
        let smooth = if chart == 0 { 10 } else { 1 };
        assert_eq!(compare["smooth"], 10);
        for (gi, study) in study_groups.iter().enumerate() {
            let expected = band(study, value, smooth);
            let curve = &compare["charts"][chart]["curves"][gi]["band"];
            let x = floats(&curve["x"]);
            let iqm = floats(&curve["iqm"]);
            let (q25, q75) = (floats(&curve["q25"]), floats(&curve["q75"]));
            assert!(x.len() > 300 && x.len() <= 401, "{}", x.len());
            assert_eq!(*x.last().unwrap(), expected.last().unwrap().0);
            for (i, &xi) in x.iter().enumerate() {
                let e = expected.iter().find(|b| b.0 == xi).unwrap();
                assert_eq!(
                    (iqm[i], q25[i], q75[i]),
                    (e.1, e.2, e.3),
                    "chart {chart} at {xi}"
                );
            }
        }
    }

    // Against oracle calls: a step's x is the seeds' mean of their distinct molecules so far.
    let by_calls = get(&server, "/api/compare?metrics=modes&x=calls").await;
    for (gi, study) in study_groups.iter().enumerate() {
        let expected = band_against(study, modes, XAxis::Calls, 1);
        let x = floats(&by_calls["charts"][0]["curves"][gi]["band"]["x"]);
        assert_eq!(*x.last().unwrap(), expected.last().unwrap().0);
    }

    // The fragment counts of the last quarter: the report's figure's shares.
    let distributions = get(&server, "/api/compare/distributions").await;
    for (got, study) in distributions.as_array().unwrap().iter().zip(&study_groups) {
        let mut counts = [0usize; 10];
        for r in &study.runs {
            for (k, c) in r.summary.frag_counts_last_quarter.iter().enumerate() {
                counts[k] += c;
            }
        }
        let n = counts.iter().sum::<usize>() as f64;
        let shares: Vec<f64> = counts.iter().map(|&c| c as f64 / n).collect();
        assert_eq!(floats(&got["fragment_share"]), shares);
        // Committed results keep no molecules: no reward histogram, said so by the count.
        assert_eq!(got["molecules"], 0);
    }

    // The modes came along: each group's gallery counts the distinct SMILES of its runs'
    // modes.jsonl at 0.875, and a mode's detail says where it was found (no tree: no molecules).
    let gallery = get(&server, "/api/compare/modes?threshold=0.875&limit=5").await;
    for (got, study) in gallery.as_array().unwrap().iter().zip(&study_groups) {
        let mut smiles = std::collections::BTreeSet::new();
        for r in &study.runs {
            for line in
                std::fs::read_to_string(Path::new(STUDY).join(&r.run.name).join("modes.jsonl"))
                    .unwrap()
                    .lines()
            {
                let mode: serde_json::Value = serde_json::from_str(line).unwrap();
                if mode["threshold"] == 0.875 {
                    smiles.insert(mode["smiles"].as_str().unwrap().to_owned());
                }
            }
        }
        assert_eq!(got["found"], smiles.len(), "{}", got["name"]);
        assert_eq!(got["modes"].as_array().unwrap().len(), 5);
    }
    let mode = &gallery[0]["modes"][0];
    let detail = get(
        &server,
        &format!(
            "/api/molecule?smiles={}&run={}",
            urlencode(mode["smiles"].as_str().unwrap()),
            mode["run"]
        ),
    )
    .await;
    assert_eq!(detail["tree"], serde_json::Value::Null);
    assert_eq!(detail["step"], mode["step"]);
    assert!(detail["found_by"]
        .as_array()
        .unwrap()
        .iter()
        .any(|f| f["run"] == mode["run"] && f["threshold"] == 0.875));

    // The final numbers: the report's table, seed by seed.
    let finals = get(&server, "/api/compare/finals").await;
    let expected = report.group_finals();
    assert_eq!(finals.as_array().unwrap().len(), expected.len());
    for (got, want) in finals.as_array().unwrap().iter().zip(&expected) {
        assert_eq!(got["seeds"], want.seeds);
        assert_eq!(got["steps"], want.steps);
        for (key, column) in [
            ("modes_0875", &want.modes_0875),
            ("modes", &want.modes),
            ("median_reward", &want.median_reward),
            ("top10_mean", &want.top10_mean),
            ("top100_mean", &want.top100_mean),
            ("fragments", &want.fragments),
            ("unique_molecules", &want.unique_molecules),
            ("train_seconds", &want.train_seconds),
            ("trajectories_per_s", &want.trajectories_per_s),
        ] {
            assert_eq!(floats(&got[key]["values"]), column.values, "{key}");
            assert_eq!(got[key]["iqm"].as_f64().unwrap(), column.iqm, "{key}");
        }
    }
    // The study in the service, and its report as a download: the same tables as the committed
    // report's, and its figures.
    let studies = get(&server, "/api/studies").await;
    assert_eq!(studies[0]["name"], "paper-sEH");
    assert_eq!(studies[0]["statuses"]["finished"], 9);
    // A listing names the runs by id; the study itself has them whole, with their groups.
    assert_eq!(
        studies[0]["runs"],
        serde_json::json!([1, 2, 3, 4, 5, 6, 7, 8, 9])
    );
    let study = get(&server, "/api/studies/1").await;
    assert_eq!(study["runs"][8]["name"], "decoupled-pcl-seed2");
    assert_eq!(study["runs"][8]["study_group"], "decoupled-pcl");
    let archive = reqwest::get(server.url("/api/studies/1/report.tar.gz"))
        .await
        .unwrap();
    assert_eq!(archive.status(), 200);
    assert_eq!(archive.headers()["content-type"], "application/gzip");
    let bytes = archive.bytes().await.unwrap();
    let mut files = std::collections::BTreeMap::new();
    let mut tar = tar::Archive::new(flate2::read::GzDecoder::new(&bytes[..]));
    for entry in tar.entries().unwrap() {
        let mut entry = entry.unwrap();
        let path = entry.path().unwrap().display().to_string();
        let mut content = Vec::new();
        std::io::Read::read_to_end(&mut entry, &mut content).unwrap();
        files.insert(path, content);
    }
    let markdown = String::from_utf8(files["paper-sEH-report/report.md"].clone()).unwrap();
    assert!(markdown.contains(&report.group_table()), "{markdown}");
    assert!(markdown.contains(&report.run_table()), "{markdown}");
    for png in ["median_reward.png", "modes_0875.png", "fragments.png"] {
        let content = &files[&format!("paper-sEH-report/{png}")];
        assert!(
            content.starts_with(b"\x89PNG") && content.len() > 10_000,
            "{png}"
        );
    }
    // The archive brings the runs' data along: `fragflow report` regenerates the same tables.
    let unpacked = tempfile::tempdir().unwrap();
    tar::Archive::new(flate2::read::GzDecoder::new(&bytes[..]))
        .unpack(unpacked.path())
        .unwrap();
    let again = Report::load(&unpacked.path().join("paper-sEH-report")).unwrap();
    assert_eq!(again.group_table(), report.group_table());
    assert_eq!(again.run_table(), report.run_table());

    // And the report's markdown table prints these same columns (its IQM [min, max]).
    let table = report.group_table();
    let tb = &expected[0];
    assert!(
        table.contains(&format!(
            "| tb | 3 | 1500 | {:.1} [{:.0}, {:.0}] |",
            tb.modes_0875.iqm, tb.modes_0875.min, tb.modes_0875.max
        )),
        "{table}"
    );
}

/// A study is checked whole before anything is stored: not a study, both forms, or a grid no run
/// can use is a 400; without weights a valid one is a 503; and nothing was created.
#[tokio::test]
async fn a_bad_study_is_refused_and_creates_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let server = common::Server::spawn(common::Server::command_without_weights(dir.path()));
    let client = reqwest::Client::new();
    let valid = "name = \"s\"\nseeds = [0]\n[[methods]]\nname = \"tb\"\nalgo = \"tb\"\n";
    for (body, status, says) in [
        (serde_json::json!({"toml": "name = "}), 400, "study:"),
        (
            serde_json::json!({"toml": valid, "study": {"name": "s"}}),
            400,
            "not both",
        ),
        (serde_json::json!({}), 400, "not both"),
        (
            serde_json::json!({"study": {"name": "s", "seeds": [0], "methods": [{"name": "m", "algo": "tb", "batch_size": 0}]}}),
            400,
            "batch_size",
        ),
        (
            serde_json::json!({"study": {"name": "s", "seeds": [0], "methods": [{"name": "m", "algo": "nope"}]}}),
            400,
            "unknown variant `nope`",
        ),
        (serde_json::json!({"toml": valid}), 503, "weights"),
    ] {
        let r = client
            .post(server.url("/api/studies"))
            .json(&body)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), status, "{body}");
        let text = r.text().await.unwrap();
        assert!(text.contains(says), "{body}: {text}");
    }
    assert_eq!(get(&server, "/api/studies").await, serde_json::json!([]));
    assert_eq!(get(&server, "/api/runs").await, serde_json::json!([]));
    let missing = reqwest::get(server.url("/api/studies/7/report.tar.gz"))
        .await
        .unwrap();
    assert_eq!(missing.status(), 404);
}
