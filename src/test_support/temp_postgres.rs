//! A throwaway PostgreSQL server for tests and benchmarks: Debian's `postgresql` package's
//! `initdb` and `pg_ctl`, run as an unprivileged user (PostgreSQL refuses root: as root, the
//! package's `postgres` account), in a temporary directory, listening on a free port of 127.0.0.1
//! with trust authentication for its one user `fragflow`.
//!
//! It stops when dropped. A watchdog process also stops it (and removes its directory) once the
//! process that started it is gone, so a test killed half-way leaves no server behind.

use std::ffi::CString;
use std::net::TcpListener;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

/// The unprivileged account that runs the server when we are root.
const SERVER_ACCOUNT: &str = "postgres";
/// The cluster's superuser, the user in every URL.
const USER: &str = "fragflow";

#[derive(Debug, thiserror::Error)]
pub enum TempPostgresError {
    #[error(
        "no PostgreSQL server programs (initdb, pg_ctl) found in /usr/lib/postgresql/*/bin or \
         FRAGFLOW_PG_BINDIR: install Debian's `postgresql` package (scripts/bootstrap.sh does)"
    )]
    NotInstalled,
    #[error(
        "running as root, PostgreSQL needs an unprivileged account and `{SERVER_ACCOUNT}` does \
         not exist (Debian's `postgresql` package creates it)"
    )]
    NoAccount,
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    #[error("{command} failed: {stderr}")]
    Failed { command: String, stderr: String },
}

type Result<T> = std::result::Result<T, TempPostgresError>;

/// A running throwaway PostgreSQL server.
#[derive(Debug)]
pub struct TempPostgres {
    bindir: PathBuf,
    /// The account that owns the data directory, when we are root.
    owner: Option<(u32, u32)>,
    root: tempfile::TempDir,
    port: u16,
}

impl TempPostgres {
    /// Creates and starts a server. `durable: false` turns off fsync (tests); benchmarks of write
    /// times keep it on, as a real deployment would.
    pub fn start(durable: bool) -> Result<Self> {
        let bindir = find_bindir().ok_or(TempPostgresError::NotInstalled)?;
        let owner = if unsafe { libc::geteuid() } == 0 {
            Some(account_ids(SERVER_ACCOUNT).ok_or(TempPostgresError::NoAccount)?)
        } else {
            None
        };
        let root = tempfile::Builder::new()
            .prefix("fragflow-pg-")
            .tempdir()
            .map_err(io("creating a temporary directory"))?;
        if let Some((uid, gid)) = owner {
            std::os::unix::fs::chown(root.path(), Some(uid), Some(gid))
                .map_err(io("handing the directory to the server's account"))?;
        }
        let port = free_port()?;
        let server = TempPostgres {
            bindir,
            owner,
            root,
            port,
        };
        let data = server.data_dir();
        server.run(
            "initdb",
            &[
                "-D",
                path_str(&data),
                "-U",
                USER,
                "--auth=trust",
                "-E",
                "UTF8",
                "--no-locale",
                "--no-sync",
            ],
        )?;
        let fsync = if durable { "on" } else { "off" };
        let options = format!(
            "-c listen_addresses=127.0.0.1 -p {port} -k {} -c fsync={fsync} \
             -c max_connections=400",
            path_str(server.root.path())
        );
        server.watch()?;
        server.run(
            "pg_ctl",
            &[
                "-D",
                path_str(&data),
                "-l",
                path_str(&server.root.path().join("server.log")),
                "-o",
                &options,
                "-w",
                "start",
            ],
        )?;
        Ok(server)
    }

    /// Creates a database; its URL.
    pub fn create_database(&self, name: &str) -> Result<String> {
        let port = self.port.to_string();
        self.run(
            "createdb",
            &["-h", "127.0.0.1", "-p", &port, "-U", USER, name],
        )?;
        Ok(self.url(name))
    }

    /// The URL of database `name` on this server.
    pub fn url(&self, name: &str) -> String {
        format!("postgres://{USER}@127.0.0.1:{}/{name}", self.port)
    }

    fn data_dir(&self) -> PathBuf {
        self.root.path().join("data")
    }

    /// `program` of the server's bindir, as the server's account.
    fn command(&self, program: &str) -> Command {
        let program = self.bindir.join(program);
        match self.owner {
            Some(_) => {
                let mut command = Command::new("runuser");
                command.args(["-u", SERVER_ACCOUNT, "--"]).arg(program);
                command
            }
            None => Command::new(program),
        }
    }

    fn run(&self, program: &str, args: &[&str]) -> Result<Output> {
        let output = self
            .command(program)
            .args(args)
            .stdin(Stdio::null())
            .output()
            .map_err(io(&format!("running {program}")))?;
        if !output.status.success() {
            return Err(TempPostgresError::Failed {
                command: format!("{program} {}", args.join(" ")),
                stderr: String::from_utf8_lossy(&output.stderr).trim().to_owned(),
            });
        }
        Ok(output)
    }

    /// Starts the watchdog: a shell in its own process group (a Ctrl-C to the tests leaves it
    /// running) that stops the server and removes its directory once this process is gone.
    fn watch(&self) -> Result<()> {
        let stop = self
            .command("pg_ctl")
            .args(["-D", path_str(&self.data_dir()), "-m", "immediate", "stop"])
            .get_args()
            .map(|a| shell_quote(&a.to_string_lossy()))
            .collect::<Vec<_>>()
            .join(" ");
        let program = shell_quote(&self.command("pg_ctl").get_program().to_string_lossy());
        let script = format!(
            "while kill -0 {pid} 2>/dev/null; do sleep 1; done; {program} {stop} >/dev/null 2>&1; \
             rm -rf {root}",
            pid = std::process::id(),
            root = shell_quote(path_str(self.root.path())),
        );
        Command::new("sh")
            .args(["-c", &script])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .process_group(0)
            .spawn()
            .map_err(io("starting the watchdog"))?;
        Ok(())
    }
}

impl Drop for TempPostgres {
    fn drop(&mut self) {
        let data = self.data_dir();
        let _ = self.run(
            "pg_ctl",
            &["-D", path_str(&data), "-m", "fast", "-w", "stop"],
        );
    }
}

/// The newest /usr/lib/postgresql/<version>/bin with initdb, or FRAGFLOW_PG_BINDIR.
fn find_bindir() -> Option<PathBuf> {
    if let Some(dir) = std::env::var_os("FRAGFLOW_PG_BINDIR") {
        return Some(PathBuf::from(dir)).filter(|d| d.join("initdb").is_file());
    }
    let mut versions: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .ok()?
        .filter_map(|entry| {
            let entry = entry.ok()?;
            let version = entry.file_name().to_str()?.parse().ok()?;
            let bin = entry.path().join("bin");
            bin.join("initdb").is_file().then_some((version, bin))
        })
        .collect();
    versions.sort();
    versions.pop().map(|(_, bin)| bin)
}

/// The uid and gid of `name`.
fn account_ids(name: &str) -> Option<(u32, u32)> {
    let name = CString::new(name).ok()?;
    // SAFETY: getpwnam returns null or a pointer to a static entry, read at once.
    let entry = unsafe { libc::getpwnam(name.as_ptr()) };
    if entry.is_null() {
        return None;
    }
    let entry = unsafe { &*entry };
    Some((entry.pw_uid, entry.pw_gid))
}

fn free_port() -> Result<u16> {
    let listener = TcpListener::bind("127.0.0.1:0").map_err(io("finding a free port"))?;
    Ok(listener
        .local_addr()
        .map_err(io("finding a free port"))?
        .port())
}

fn path_str(path: &Path) -> &str {
    path.to_str().expect("temporary paths are UTF-8")
}

fn shell_quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

fn io(what: &str) -> impl FnOnce(std::io::Error) -> TempPostgresError + '_ {
    move |source| TempPostgresError::Io {
        what: what.to_owned(),
        source,
    }
}

/// One server for the whole test process, started at first use (the watchdog stops it when the
/// process exits). Without PostgreSQL installed it says so loudly and gives None, so the
/// PostgreSQL half of a test is skipped; in CI (`CI` set) that is a failure instead.
pub fn shared_for_tests() -> Option<&'static TempPostgres> {
    static SERVER: std::sync::OnceLock<std::result::Result<TempPostgres, String>> =
        std::sync::OnceLock::new();
    match SERVER.get_or_init(|| TempPostgres::start(false).map_err(|e| e.to_string())) {
        Ok(server) => Some(server),
        Err(why) if std::env::var_os("CI").is_some() => {
            panic!("PostgreSQL could not start: {why}")
        }
        Err(why) => {
            eprintln!("\n!!!!!!!! SKIPPED the PostgreSQL half: {why} !!!!!!!!\n");
            None
        }
    }
}

/// A fresh database on [`shared_for_tests`]'s server: its URL (None when skipped).
pub fn fresh_database_for_tests() -> Option<String> {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let server = shared_for_tests()?;
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    let name = format!("test_{}_{n}", std::process::id());
    Some(
        server
            .create_database(&name)
            .unwrap_or_else(|e| panic!("creating a test database: {e}")),
    )
}
