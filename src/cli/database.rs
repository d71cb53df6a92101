//! The `--db` flag of the commands that open the service's database (`serve`, `import`).

use fragflow::storage::Database;

#[derive(Debug, Clone, clap::Args)]
pub struct DatabaseArgs {
    /// The service's database: a SQLite file (created if missing) or a PostgreSQL URL
    /// (postgres://user[:password]@host[:port]/database; the database must exist).
    #[arg(
        long,
        env = "FRAGFLOW_DB",
        hide_env_values = true,
        default_value = "fragflow-data/fragflow.sqlite"
    )]
    pub db: Database,
}
