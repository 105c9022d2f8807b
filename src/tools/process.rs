//! How the tools start, find and stop the other processes (the simulator, the runtime, the
//! load generator): one child handle that is always reaped, and one rule for finding the
//! workspace's binaries. The integration tests use the same two.

use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use rustix::process::{kill_process, Pid, Signal};

#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    #[error("{name} not found beside {exe} (looked in {looked}): build every binary first with `cargo build --release --workspace`, or set {env}")]
    Missing { name: String, exe: PathBuf, looked: String, env: String },
    #[error("cannot locate this executable: {0}")]
    CurrentExe(std::io::Error),
    #[error("cannot start {what}: {source}")]
    Spawn { what: String, source: std::io::Error },
}

/// A workspace binary (`sim_bridge`, `e2enav`, `e2enav-stress`): `$E2ENAV_<NAME>` if set (name
/// upper-cased, `-` → `_`), else the file of that name beside the running executable, or one
/// folder up (a test binary runs from `target/<profile>/deps/`). Never built on demand: a
/// missing binary is an error that says how to build it.
pub fn sibling_binary(name: &str) -> Result<PathBuf, ProcessError> {
    let env = format!("E2ENAV_{}", name.to_ascii_uppercase().replace('-', "_"));
    if let Some(p) = std::env::var_os(&env) {
        return Ok(PathBuf::from(p));
    }
    let exe = std::env::current_exe().map_err(ProcessError::CurrentExe)?;
    let candidates: Vec<PathBuf> = exe.ancestors().skip(1).take(2).map(|d| d.join(name)).collect();
    if let Some(found) = candidates.iter().find(|p| p.is_file()) {
        return Ok(found.clone());
    }
    let looked = candidates.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
    Err(ProcessError::Missing { name: name.into(), exe, looked, env })
}

/// A child process that is killed and reaped when dropped, so no process or stale iceoryx2
/// node outlives its owner (also on an early `?` return or a panic).
#[derive(Debug)]
pub struct Reaped(Option<Child>);

impl Reaped {
    /// Spawn `cmd`; `what` names it in the error.
    pub fn spawn(cmd: &mut Command, what: &str) -> Result<Self, ProcessError> {
        cmd.spawn().map(|c| Self(Some(c))).map_err(|source| ProcessError::Spawn { what: what.into(), source })
    }

    pub fn new(child: Child) -> Self {
        Self(Some(child))
    }

    pub fn child(&mut self) -> &mut Child {
        self.0.as_mut().expect("present until dropped")
    }

    pub fn id(&self) -> u32 {
        self.0.as_ref().expect("present until dropped").id()
    }

    /// SIGINT: the graceful stop every e2enav process handles (like Ctrl-C).
    pub fn interrupt(&mut self) {
        self.signal(Signal::INT);
    }

    /// SIGTERM: the stop a supervisor sends; handled like SIGINT.
    pub fn terminate(&mut self) {
        self.signal(Signal::TERM);
    }

    /// SIGSTOP: freeze the process where it stands (a stalled peer, in tests).
    pub fn pause(&mut self) {
        self.signal(Signal::STOP);
    }

    /// SIGCONT: let a paused process go on.
    pub fn resume(&mut self) {
        self.signal(Signal::CONT);
    }

    fn signal(&mut self, sig: Signal) {
        // A child that already exited (and was not reaped yet) still has its pid: no error.
        // One that was reaped cannot be signalled and needs none.
        if let Ok(None) = self.child().try_wait() {
            if let Some(pid) = Pid::from_raw(self.id() as i32) {
                let _ = kill_process(pid, sig);
            }
        }
    }

    /// Wait for exit up to `timeout`; `None` if it is still running then.
    pub fn wait_for(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let until = Instant::now() + timeout;
        loop {
            match self.child().try_wait() {
                Ok(Some(s)) => return Some(s),
                Ok(None) if Instant::now() < until => std::thread::sleep(Duration::from_millis(20)),
                _ => return None,
            }
        }
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A child's stderr, read on a thread as it comes and kept as its last `keep` bytes: a child
/// that writes more than a pipe holds (64 KiB on Linux) to a stderr nobody reads until it exits
/// would block in its next write — a long evaluation's runtime, say, warning on every tick.
#[derive(Debug)]
pub struct StderrTail(Option<std::thread::JoinHandle<Vec<u8>>>);

impl StderrTail {
    /// Take `child`'s piped stderr (nothing to read if it was not piped).
    pub fn capture(child: &mut Child, keep: usize) -> Self {
        let Some(mut pipe) = child.stderr.take() else { return Self(None) };
        Self(Some(std::thread::spawn(move || {
            use std::io::Read;
            let (mut tail, mut buf) = (Vec::new(), [0u8; 8192]);
            // A read error ends the capture with what was read: the text is for the operator.
            while let Ok(n @ 1..) = pipe.read(&mut buf) {
                tail.extend_from_slice(&buf[..n]);
                if tail.len() > 2 * keep {
                    tail.drain(..tail.len() - keep);
                }
            }
            if tail.len() > keep {
                tail.drain(..tail.len() - keep);
            }
            tail
        })))
    }

    /// What was written, trimmed; waits until the pipe closes (the child has exited).
    pub fn text(mut self) -> String {
        let bytes = self.0.take().and_then(|h| h.join().ok()).unwrap_or_default();
        String::from_utf8_lossy(&bytes).trim().to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_writing_more_than_a_pipe_holds_to_stderr_is_not_blocked_and_its_tail_is_kept() {
        // 1 MiB to stderr, then a marker: unread, the child would block at 64 KiB forever.
        let mut cmd = Command::new("sh");
        cmd.args(["-c", "head -c 1048576 /dev/zero | tr '\\0' x >&2; echo last-words >&2; exit 3"]).stderr(std::process::Stdio::piped());
        let mut c = Reaped::spawn(&mut cmd, "sh").unwrap();
        let tail = StderrTail::capture(c.child(), 4096);
        let st = c.wait_for(Duration::from_secs(20)).expect("the child exits: its stderr is drained");
        assert_eq!(st.code(), Some(3));
        let text = tail.text();
        assert!(text.ends_with("last-words"), "{}", &text[text.len().saturating_sub(40)..]);
        assert!(text.len() <= 4096 && text.len() > 4000, "kept {} bytes", text.len());
    }

    #[test]
    fn terminate_stops_a_child_and_signalling_it_again_is_harmless() {
        // SIGTERM, not SIGINT: a background shell (nohup, CI) starts children with SIGINT
        // ignored, and `sleep` installs no handler (e2enav's processes do: tests/closed_loop.rs).
        let mut c = Reaped::spawn(Command::new("sleep").arg("30"), "sleep").unwrap();
        assert!(c.wait_for(Duration::from_millis(100)).is_none(), "still running");
        c.terminate();
        let st = c.wait_for(Duration::from_secs(5)).expect("SIGTERM ends sleep");
        assert!(!st.success());
        c.terminate();
        c.interrupt();
    }

    #[test]
    fn a_missing_binary_says_how_to_build_it() {
        let e = sibling_binary("no-such-e2enav-binary").unwrap_err().to_string();
        assert!(e.contains("no-such-e2enav-binary") && e.contains("cargo build --release --workspace") && e.contains("E2ENAV_NO_SUCH_E2ENAV_BINARY"), "{e}");
    }
}
