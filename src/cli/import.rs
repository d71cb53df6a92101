//! `fragflow import`: a study's runs into the service's database, for the dashboard to compare.

use std::path::PathBuf;

use anyhow::Context;
use fragflow::storage::Store;
use fragflow::study::import::import_study;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The study directory (the --out of `fragflow study`, or committed results such as
    /// docs/results/paper-sEH).
    dir: PathBuf,
    #[command(flatten)]
    database: super::database::DatabaseArgs,
    /// The service's data directory, as `fragflow serve --data-dir`.
    #[arg(long, default_value = "fragflow-data")]
    data_dir: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let db = &args.database.db;
        let store = Store::connect(db)
            .await
            .with_context(|| format!("opening the database {db}"))?;
        let runs_dir = args.data_dir.join("runs");
        let ids = import_study(&store, &args.dir, |id| {
            runs_dir.join(id.to_string()).display().to_string()
        })
        .await
        .with_context(|| format!("importing {}", args.dir.display()))?;
        println!(
            "imported {} runs of {} into {} (ids {})",
            ids.len(),
            args.dir.display(),
            db,
            ids.iter()
                .map(i64::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        );
        Ok(())
    })
}
