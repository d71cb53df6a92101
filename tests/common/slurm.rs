//! A one-node Slurm cluster for a test: Debian's slurmctld and slurmd (package `slurm-wlm`) on
//! free ports of 127.0.0.1, their state, spool and logs in a temporary directory, no munge
//! (auth/none: nothing but this machine can reach them). Both daemons stop when it is dropped.
//! It needs root (slurmd starts the jobs as their users); elsewhere the test says loudly that it
//! skipped, and in CI that is a failure.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub struct Slurm {
    dir: tempfile::TempDir,
    daemons: Vec<Child>,
}

impl Slurm {
    pub fn start() -> Option<Slurm> {
        let missing = ["slurmctld", "slurmd", "sbatch"].into_iter().find(|p| {
            Command::new("which")
                .arg(p)
                .output()
                .map_or(true, |o| !o.status.success())
        });
        let why = match (missing, unsafe { libc::geteuid() } == 0) {
            (Some(program), _) => format!("{program} is not installed (Debian's slurm-wlm)"),
            (None, false) => "slurmd needs root".to_owned(),
            (None, true) => return Some(Self::start_cluster()),
        };
        if std::env::var_os("CI").is_some() {
            panic!("the Slurm test cannot run: {why}");
        }
        eprintln!("\n!!!!!!!! SKIPPED the live Slurm test: {why} !!!!!!!!\n");
        None
    }

    fn start_cluster() -> Slurm {
        let dir = tempfile::Builder::new()
            .prefix("fragflow-slurm-")
            .tempdir()
            .unwrap();
        for sub in ["state", "spool"] {
            std::fs::create_dir(dir.path().join(sub)).unwrap();
        }
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap();
        let host = host.trim().split('.').next().unwrap().to_owned();
        let [ctld_port, d_port] = [free_port(), free_port()];
        let at = |name: &str| dir.path().join(name).display().to_string();
        let conf = format!(
            "ClusterName=fragflowtest\n\
             SlurmctldHost={host}(127.0.0.1)\n\
             SlurmctldPort={ctld_port}\n\
             SlurmdPort={d_port}\n\
             SlurmUser=root\n\
             SlurmdUser=root\n\
             AuthType=auth/none\n\
             CredType=cred/none\n\
             StateSaveLocation={state}\n\
             SlurmdSpoolDir={spool}\n\
             SlurmctldPidFile={ctld_pid}\n\
             SlurmdPidFile={d_pid}\n\
             SlurmctldLogFile={ctld_log}\n\
             SlurmdLogFile={d_log}\n\
             ProctrackType=proctrack/linuxproc\n\
             TaskPlugin=task/none\n\
             MpiDefault=none\n\
             ReturnToService=2\n\
             SelectType=select/cons_tres\n\
             SelectTypeParameters=CR_CPU\n\
             KillWait=60\n\
             JobCompType=jobcomp/none\n\
             AccountingStorageType=accounting_storage/none\n\
             JobAcctGatherType=jobacct_gather/none\n\
             NodeName={host} NodeAddr=127.0.0.1 CPUs=2 State=UNKNOWN\n\
             PartitionName=test Nodes={host} Default=YES MaxTime=INFINITE State=UP\n",
            state = at("state"),
            spool = at("spool"),
            ctld_pid = at("slurmctld.pid"),
            d_pid = at("slurmd.pid"),
            ctld_log = at("slurmctld.log"),
            d_log = at("slurmd.log"),
        );
        std::fs::write(dir.path().join("slurm.conf"), conf).unwrap();
        let mut slurm = Slurm {
            dir,
            daemons: Vec::new(),
        };
        for daemon in [&["slurmctld", "-D", "-i"][..], &["slurmd", "-D"][..]] {
            let child = Command::new(daemon[0])
                .args(&daemon[1..])
                .arg("-f")
                .arg(slurm.conf())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
            slurm.daemons.push(child);
        }
        let start = Instant::now();
        loop {
            let idle = slurm
                .command("sinfo")
                .args(["-h", "-o", "%t"])
                .output()
                .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "idle");
            if idle {
                return slurm;
            }
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "hang guard: the Slurm node is not idle after 60 s; see {}",
                slurm.dir.path().display()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    pub fn conf(&self) -> PathBuf {
        self.dir.path().join("slurm.conf")
    }

    /// A Slurm client command (sbatch, squeue, scontrol, ...) for this cluster.
    pub fn command(&self, program: &str) -> Command {
        let mut command = Command::new(program);
        command.env("SLURM_CONF", self.conf());
        command
    }

    /// Whether the job (array) still has tasks queued or running.
    pub fn active(&self, job: &str) -> bool {
        let out = self
            .command("squeue")
            .args(["-h", "-j", job, "-o", "%i %t"])
            .output()
            .unwrap();
        !String::from_utf8_lossy(&out.stdout).trim().is_empty()
    }

    /// The log directory (for a failure message).
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        for daemon in &mut self.daemons {
            let _ = daemon.kill();
            let _ = daemon.wait();
        }
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}
