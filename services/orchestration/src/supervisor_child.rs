//! One supervised child process: spawned in its own process group (a Ctrl-C reaches only the
//! supervisor, which then stops the children in order), stderr to `run/<name>.log`, ready
//! when it has created `run/<name>.ready`.

use crate::error::{Result, RunError};
use fleet::error::{FileOp, OnFile};
use fleet::spec::ServiceSpec;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// What to start.
#[derive(Debug, Clone)]
pub struct ChildSpec {
    /// `sim`, `trainer`, `ranger` or `aggregator`.
    pub kind: String,
    /// Unique name, e.g. `ranger-r1` (file stem of its log, status, report and ready mark).
    pub name: String,
    /// The service and its options (the supervisor sets the zenoh endpoints, the run folder
    /// and the name when it starts it).
    pub service: ServiceSpec,
    /// A zenoh peer: started with `--listen tcp/127.0.0.1:0` and `--connect` to the services
    /// already running (added at spawn time, so a restart connects to the live ones).
    pub zenoh_peer: bool,
    /// Public zenoh endpoints it listens on besides its loopback port (`--listen` of `run`).
    pub public_listen: Vec<String>,
    /// Its scheduling niceness (0: as the supervisor's), set by starting it under `nice`.
    pub nice: i32,
}

/// glibc's environment variable bounding its malloc arenas (read at the process's start).
pub const MALLOC_ARENA_MAX: &str = "MALLOC_ARENA_MAX";

/// The aggregator's malloc arenas, unless the environment already says (issue 29): with glibc's
/// default (8 per core) the aggregator's threads beside the merging (closure searches, folds,
/// redraws, snapshot encodes) each keep an arena whose freed pages stay resident, and the
/// process's memory rose ~7–10 MiB an hour in steps while what it held did not grow
/// (BENCHMARKS.md, "A whole shift"). The shipped systemd unit sets the same.
pub const AGGREGATOR_MALLOC_ARENAS: &str = "2";

/// The allocator setting a child of `kind` gets (`None`: none, or the environment already has
/// one, `already_set`).
pub fn allocator_env(kind: &str, already_set: bool) -> Option<(&'static str, &'static str)> {
    (kind == "aggregator" && !already_set).then_some((MALLOC_ARENA_MAX, AGGREGATOR_MALLOC_ARENAS))
}

/// The niceness of the simulator drivers. They stand in for the world and its cameras, which on
/// real robots run on hardware of their own: on a shared host they must not take the CPU the
/// robots' services and the aggregator need (BENCHMARKS.md: on 2 cores the p99 from frame
/// received to merged went from 30 to 15–21 ms in the default fleet at 10 Hz).
pub const SIM_NICE: i32 = 10;

impl ChildSpec {
    /// A spec; its run folder and name are set at spawn time.
    pub fn new(kind: &str, name: String, service: ServiceSpec) -> Self {
        Self {
            kind: kind.to_owned(),
            name,
            service,
            zenoh_peer: false,
            public_listen: Vec::new(),
            nice: 0,
        }
    }

    /// A zenoh peer's spec (see [`ChildSpec::zenoh_peer`]).
    pub fn zenoh_peer(kind: &str, name: String, service: ServiceSpec) -> Self {
        Self {
            zenoh_peer: true,
            ..Self::new(kind, name, service)
        }
    }
}

/// A running (or finished) child.
#[derive(Debug)]
pub struct Child {
    /// What it is.
    pub spec: ChildSpec,
    process: std::process::Child,
    log: PathBuf,
    ready: PathBuf,
    status: Option<ExitStatus>,
    stopping: bool,
    /// The zenoh endpoints it listens on (from its ready mark).
    pub listen: Vec<String>,
}

impl Child {
    /// Starts `exe` with `args` (the spec's service as the supervisor completed it).
    pub fn spawn(spec: ChildSpec, args: &[String], exe: &Path, run_dir: &Path) -> Result<Self> {
        let log = run_dir.join(format!("{}.log", spec.name));
        let ready = run_dir.join(format!("{}.ready", spec.name));
        let stderr = std::fs::File::create(&log).on_file(FileOp::Create, &log)?;
        let mut argv: Vec<std::ffi::OsString> = vec![exe.into()];
        argv.extend(args.iter().map(Into::into));
        let start =
            |program: &std::ffi::OsStr, args: &[std::ffi::OsString]| -> Result<std::io::Result<std::process::Child>> {
                let stderr = stderr.try_clone().on_file(FileOp::Open, &log)?;
                let mut command = Command::new(program);
                if let Some((key, value)) = allocator_env(&spec.kind, std::env::var_os(MALLOC_ARENA_MAX).is_some()) {
                    command.env(key, value);
                }
                Ok(command
                    .args(args)
                    .stdin(Stdio::null())
                    .stdout(Stdio::null())
                    .stderr(stderr)
                    .process_group(0)
                    .spawn())
            };
        // `nice` execs the program: the pid (and process group) the supervisor signals is the
        // child's own. Without `nice` on the host, the child runs at the normal priority.
        let niced = if spec.nice == 0 {
            None
        } else {
            let mut args: Vec<std::ffi::OsString> = vec!["-n".into(), spec.nice.to_string().into()];
            args.extend(argv.iter().cloned());
            match start("nice".as_ref(), &args)? {
                Ok(process) => Some(process),
                Err(e) => {
                    tracing::warn!(child = spec.name, error = %e, "no `nice` here: started at the normal priority");
                    None
                }
            }
        };
        let process = match niced {
            Some(process) => process,
            None => start(&argv[0], &argv[1..])?.map_err(|source| RunError::Process {
                what: format!("starting {} ({})", spec.name, exe.display()),
                source,
            })?,
        };
        Ok(Self {
            spec,
            process,
            log,
            ready,
            status: None,
            stopping: false,
            listen: Vec::new(),
        })
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.process.id()
    }

    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.process.try_wait().ok().flatten();
        }
        self.status
    }

    /// The last lines of its log (for error messages).
    pub fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        if lines.is_empty() {
            return "(the log is empty: RUST_LOG=info, or debug, logs more)".into();
        }
        lines[lines.len().saturating_sub(12)..].join("\n")
    }

    fn failure(&self, status: ExitStatus) -> RunError {
        RunError::Supervision(format!(
            "service {} exited with {status}; the end of {}:\n{}",
            self.spec.name,
            self.log.display(),
            self.log_tail()
        ))
    }

    /// Waits until the child marks itself ready; errors if it exits first or times out.
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<()> {
        let start = Instant::now();
        while !self.ready.exists() {
            if let Some(status) = self.poll() {
                return Err(self.failure(status));
            }
            if start.elapsed() > timeout {
                return Err(RunError::Supervision(format!(
                    "service {} not ready within {timeout:?}; the end of its log:\n{}",
                    self.spec.name,
                    self.log_tail()
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.listen = fleet::report_dir::read_ready(&self.ready)?.listen;
        if self.spec.zenoh_peer && self.listen.is_empty() {
            return Err(RunError::Supervision(format!(
                "service {} is ready but names no zenoh endpoint it listens on",
                self.spec.name
            )));
        }
        Ok(())
    }

    /// Whether it has exited successfully.
    pub fn exited_ok(&mut self) -> bool {
        self.poll().is_some_and(|s| s.success())
    }

    /// An error if it exited when not asked to (simulator drivers may exit successfully).
    pub fn unexpected_exit(&mut self) -> Option<RunError> {
        let status = self.poll()?;
        if self.stopping || (status.success() && self.spec.kind == "sim") {
            return None;
        }
        Some(self.failure(status))
    }

    /// Asks it to stop (SIGTERM).
    pub fn terminate(&mut self) {
        self.stopping = true;
        if self.poll().is_some() {
            return;
        }
        let sent = Command::new("kill")
            .args(["-TERM", &self.pid().to_string()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        if !sent.is_ok_and(|s| s.success()) {
            tracing::warn!(service = %self.spec.name, "could not send SIGTERM");
        }
    }

    /// Kills it (SIGKILL) and reaps it.
    pub fn kill(&mut self) -> Result<()> {
        self.stopping = true;
        let process = |what: &str| {
            let what = format!("{what} {}", self.spec.name);
            move |source| RunError::Process { what, source }
        };
        self.process.kill().map_err(process("killing"))?;
        self.status = Some(self.process.wait().map_err(process("reaping"))?);
        Ok(())
    }

    /// Waits for it to exit after [`Child::terminate`]; errors if it failed or hangs (then it
    /// is killed).
    pub fn wait_exit(&mut self, timeout: Duration) -> Result<()> {
        let start = Instant::now();
        loop {
            if let Some(status) = self.poll() {
                if status.success() {
                    return Ok(());
                }
                return Err(self.failure(status));
            }
            if start.elapsed() > timeout {
                let _ = self.kill();
                return Err(RunError::Supervision(format!(
                    "service {} did not stop within {timeout:?}: killed",
                    self.spec.name
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Child {
    fn drop(&mut self) {
        // Never leave a child behind (a supervisor error or panic).
        if self.poll().is_none() {
            let _ = self.process.kill();
            let _ = self.process.wait();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_aggregator_gets_two_malloc_arenas_and_an_operators_setting_wins() {
        assert_eq!(allocator_env("aggregator", false), Some(("MALLOC_ARENA_MAX", "2")));
        assert_eq!(allocator_env("aggregator", true), None);
        for kind in ["sim", "trainer", "ranger"] {
            assert_eq!(allocator_env(kind, false), None, "{kind}");
        }
    }
}
