//! The `command` component: a scorer in a long-lived child process. For each batch fragflow writes
//! the request ([`super::protocol`]) as one line to the scorer's stdin and reads the reply as one
//! line from its stdout. stdout carries replies only: a scorer's logs go to stderr, whose last
//! lines fragflow keeps for its error messages.
//!
//! A batch that gets no valid reply (the process exits, its reply is not the protocol's, or none
//! comes within `timeout_s`) is an attempt failed: the process is killed, a new one started and the
//! batch sent again. `max_failures` failed attempts in a row end scoring with
//! [`ScorerError::CrashLoop`], which carries the scorer's last stderr lines. A molecule the scorer
//! rejects (null) is not a failed attempt: it is a molecule without a score, reported with the
//! scorer's message.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::protocol::{read_reply, Request, ScorerError, Scores};

/// How many of the scorer's last stderr lines an error shows, and how many characters of each.
pub const STDERR_TAIL_LINES: usize = 20;
const STDERR_LINE_CHARS: usize = 2000;

/// The longest reply line read (a longer one is not the protocol's).
const MAX_REPLY_BYTES: u64 = 64 << 20;

/// How a `command` component runs its scorer.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandSettings {
    /// The program and its arguments (no shell: a program path and its argv).
    pub argv: Vec<String>,
    /// How long one batch may take, from the request written to the reply read.
    pub timeout: Duration,
    /// Failed attempts in a row that end scoring.
    pub max_failures: u32,
}

/// One started scorer process.
struct Process {
    child: Child,
    stdin: ChildStdin,
    /// Reply lines (or why reading failed), from the thread reading its stdout; closed at its EOF.
    replies: Receiver<Result<String, String>>,
}

/// A `command` component's scorer: the process is started on the first batch and restarted after
/// a failed attempt.
pub struct CommandScorer {
    component: String,
    settings: CommandSettings,
    process: Option<Process>,
    next_id: u64,
    /// The last stderr lines of every process started, newest last.
    stderr: Arc<Mutex<VecDeque<String>>>,
    /// Processes started so far.
    starts: u64,
}

impl CommandScorer {
    /// The scorer of the component named `component`; nothing is started yet.
    pub fn new(component: &str, settings: CommandSettings) -> Self {
        CommandScorer {
            component: component.to_owned(),
            settings,
            process: None,
            next_id: 1,
            stderr: Arc::new(Mutex::new(VecDeque::new())),
            starts: 0,
        }
    }

    /// How many processes were started (1 after a first batch without failure).
    pub fn starts(&self) -> u64 {
        self.starts
    }

    /// One score or the scorer's reason per SMILES, in order; an error when `max_failures` attempts
    /// in a row got no valid reply.
    pub fn score(&mut self, smiles: &[String]) -> Result<Scores, ScorerError> {
        if smiles.is_empty() {
            return Ok(Vec::new());
        }
        let mut failures = 0;
        loop {
            match self.attempt(smiles) {
                Ok(scores) => return Ok(scores),
                Err(why) => {
                    self.stop();
                    failures += 1;
                    if failures >= self.settings.max_failures {
                        return Err(ScorerError::CrashLoop {
                            component: self.component.clone(),
                            failures,
                            last: why,
                            stderr: self.stderr_tail(),
                        });
                    }
                    tracing::warn!(
                        "scorer of component `{}`: {why}; restarting it and sending the batch \
                         again (failure {failures} of at most {} in a row)",
                        self.component,
                        self.settings.max_failures
                    );
                }
            }
        }
    }

    /// One request and its reply, or why there was no valid reply.
    fn attempt(&mut self, smiles: &[String]) -> Result<Scores, String> {
        let process = match &mut self.process {
            Some(process) => process,
            empty => {
                self.starts += 1;
                empty.insert(spawn(&self.settings.argv, &self.stderr)?)
            }
        };
        let id = self.next_id;
        self.next_id += 1;
        let mut line = Request { id, smiles }.to_json();
        line.push('\n');
        process
            .stdin
            .write_all(line.as_bytes())
            .and_then(|()| process.stdin.flush())
            .map_err(|e| format!("could not send the batch ({e}): {}", exit_of(process)))?;
        let reply = match process.replies.recv_timeout(self.settings.timeout) {
            Ok(Ok(reply)) => reply,
            Ok(Err(why)) => return Err(why),
            Err(RecvTimeoutError::Timeout) => {
                return Err(format!(
                    "no reply within the batch timeout of {:.1} s (timeout_s)",
                    self.settings.timeout.as_secs_f64()
                ))
            }
            Err(RecvTimeoutError::Disconnected) => {
                return Err(format!(
                    "it closed stdout before replying: {}",
                    exit_of(process)
                ))
            }
        };
        read_reply(&reply, id, smiles.len())
    }

    /// Kills the process, if one runs (the next batch starts another).
    fn stop(&mut self) {
        if let Some(mut process) = self.process.take() {
            let _ = process.child.kill();
            let _ = process.child.wait();
        }
    }

    fn stderr_tail(&self) -> String {
        let tail = self.stderr.lock().map(|t| t.clone()).unwrap_or_default();
        if tail.is_empty() {
            "(it wrote nothing to stderr)".to_owned()
        } else {
            tail.into_iter().collect::<Vec<_>>().join("\n")
        }
    }
}

impl Drop for CommandScorer {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Starts the scorer, with threads reading its stdout (reply lines) and stderr (the tail).
fn spawn(argv: &[String], tail: &Arc<Mutex<VecDeque<String>>>) -> Result<Process, String> {
    let (program, args) = argv
        .split_first()
        .ok_or("`command` is empty: give the program and its arguments")?;
    let mut child = Command::new(program)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("could not start `{program}`: {e}"))?;
    let (Some(stdin), Some(stdout), Some(stderr)) =
        (child.stdin.take(), child.stdout.take(), child.stderr.take())
    else {
        let _ = child.kill();
        return Err("the scorer's pipes were not opened".into());
    };
    let (tx, replies) = mpsc::channel();
    std::thread::Builder::new()
        .name("scorer-stdout".into())
        .spawn(move || read_replies(stdout, &tx))
        .map_err(|e| format!("could not start a thread to read the scorer: {e}"))?;
    let tail = Arc::clone(tail);
    std::thread::Builder::new()
        .name("scorer-stderr".into())
        .spawn(move || keep_tail(stderr, &tail))
        .map_err(|e| format!("could not start a thread to read the scorer's stderr: {e}"))?;
    Ok(Process {
        child,
        stdin,
        replies,
    })
}

/// Sends each stdout line until EOF, or why a line could not be read.
fn read_replies(stdout: impl Read, tx: &mpsc::Sender<Result<String, String>>) {
    let mut reader = BufReader::new(stdout);
    loop {
        let mut line = Vec::new();
        let read = (&mut reader)
            .take(MAX_REPLY_BYTES)
            .read_until(b'\n', &mut line);
        let sent = match read {
            Ok(0) => return,
            Ok(n) if n as u64 == MAX_REPLY_BYTES && !line.ends_with(b"\n") => {
                let _ = tx.send(Err(format!(
                    "a reply line is longer than {MAX_REPLY_BYTES} bytes"
                )));
                return;
            }
            Ok(_) => {
                tx.send(String::from_utf8(line).map_err(|_| "its reply is not UTF-8".to_owned()))
            }
            Err(e) => {
                let _ = tx.send(Err(format!("reading its reply failed: {e}")));
                return;
            }
        };
        if sent.is_err() {
            return;
        }
    }
}

/// Keeps the last [`STDERR_TAIL_LINES`] stderr lines (each cut to 2000 characters for display).
fn keep_tail(stderr: impl Read, tail: &Mutex<VecDeque<String>>) {
    for line in BufReader::new(stderr).split(b'\n') {
        let Ok(line) = line else { return };
        let line: String = String::from_utf8_lossy(&line)
            .chars()
            .take(STDERR_LINE_CHARS)
            .collect();
        if let Ok(mut tail) = tail.lock() {
            if tail.len() == STDERR_TAIL_LINES {
                tail.pop_front();
            }
            tail.push_back(line);
        }
    }
}

/// How the process ended, if it has.
fn exit_of(process: &mut Process) -> String {
    // Its stdout closed: give it a moment to be reaped so that the status can be named.
    for _ in 0..20 {
        if let Ok(Some(status)) = process.child.try_wait() {
            return format!("the scorer exited ({status})");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    "the scorer is still running".to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scorer in Python: each SMILES scores its length / 100; `fault` names what goes wrong.
    fn python(fault: &str) -> Vec<String> {
        let script = format!(
            r#"
import json, sys, time
fault = {fault:?}
sys.stderr.write("scorer ready\n"); sys.stderr.flush()
for line in sys.stdin:
    req = json.loads(line)
    if fault == "exit":
        sys.stderr.write("fatal: no model weights\n"); sys.stderr.flush(); sys.exit(3)
    if fault == "hang":
        time.sleep(60)
    if fault == "garbage":
        print("hello", flush=True); continue
    if fault == "wrong-id":
        req["id"] += 1
    scores = [None if "N" in s else len(s) / 100 for s in req["smiles"]]
    errors = ["nitrogen" if "N" in s else None for s in req["smiles"]]
    print(json.dumps({{"id": req["id"], "scores": scores, "errors": errors}}), flush=True)
"#
        );
        vec!["python3".into(), "-c".into(), script]
    }

    fn scorer(fault: &str, timeout_ms: u64) -> CommandScorer {
        CommandScorer::new(
            "ext",
            CommandSettings {
                argv: python(fault),
                timeout: Duration::from_millis(timeout_ms),
                max_failures: 2,
            },
        )
    }

    fn smiles(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn scores_each_smiles_and_names_a_rejection() {
        let mut s = scorer("", 10_000);
        let out = s.score(&smiles(&["CCO", "CCN", "c1ccccc1"])).unwrap();
        assert_eq!(out[0], Ok(0.03));
        assert!(out[1].as_ref().unwrap_err().contains("nitrogen"));
        assert_eq!(out[2], Ok(0.08));
        // The same process serves the next batch.
        assert_eq!(s.score(&smiles(&["C"])).unwrap(), vec![Ok(0.01)]);
        assert!(s.score(&[]).unwrap().is_empty());
    }

    #[test]
    fn a_crash_loop_carries_the_reason_and_the_stderr() {
        for (fault, reason) in [
            ("exit", "exited"),
            ("hang", "timeout"),
            ("garbage", "not the protocol's"),
            ("wrong-id", "replied to request"),
        ] {
            let mut s = scorer(fault, 1500);
            let err = s.score(&smiles(&["CCO"])).unwrap_err().to_string();
            assert!(err.contains("2 time(s) in a row"), "{fault}: {err}");
            assert!(err.contains(reason), "{fault}: {err}");
            assert!(err.contains("scorer ready"), "{fault}: {err}");
            if fault == "exit" {
                assert!(err.contains("fatal: no model weights"), "{err}");
            }
        }
        let mut missing = CommandScorer::new(
            "ext",
            CommandSettings {
                argv: vec!["/nonexistent/scorer".into()],
                timeout: Duration::from_secs(1),
                max_failures: 1,
            },
        );
        let err = missing.score(&smiles(&["C"])).unwrap_err().to_string();
        assert!(
            err.contains("could not start `/nonexistent/scorer`"),
            "{err}"
        );
    }
}
