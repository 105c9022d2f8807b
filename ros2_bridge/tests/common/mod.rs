//! What the bridge's process tests share: where the repository and the workspace's binaries
//! are, a network namespace for the DDS peers, and child processes reaped with their process group.
// Each test file uses part of this module.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// A workspace binary: `$env` if set, else `name` beside this test binary (`cargo test
/// --release --workspace` builds it).
pub fn workspace_bin(name: &str, env: &str) -> PathBuf {
    if let Some(p) = std::env::var_os(env) {
        return PathBuf::from(p);
    }
    let exe = std::env::current_exe().unwrap();
    let found = exe.ancestors().skip(1).take(2).map(|d| d.join(name)).find(|p| p.is_file());
    found.unwrap_or_else(|| panic!("the binary `{name}` is not beside {} (build the workspace: `cargo build --release --workspace`, or set {env})", exe.display()))
}

/// `unshare` flags that give a child a fresh network namespace with loopback up (`-n` as root,
/// else `-rn`). Panics, naming what was tried, if neither works: DDS discovery must not leave
/// the machine, so the tests never fall back to the host's network.
pub fn netns_flags() -> &'static str {
    let mut tried = Vec::new();
    for flags in ["-n", "-rn"] {
        match Command::new("unshare").args([flags, "--", "sh", "-c", "ip link set lo up && ip -o link show lo"]).output() {
            Ok(o) if o.status.success() => return flags,
            Ok(o) => tried.push(format!("`unshare {flags}`: {}", String::from_utf8_lossy(&o.stderr).trim())),
            Err(e) => tried.push(format!("`unshare {flags}`: {e}")),
        }
    }
    panic!("cannot create a network namespace for the DDS peers, and DDS discovery must not leave the machine; tried {} (needs root, or unprivileged user namespaces, and iproute2's `ip`)", tried.join("; "));
}

/// Kills the child (and, for the namespace shell, its process group) when the test ends.
pub struct Reaped(pub Child);

impl Reaped {
    /// SIGTERM the child's own process group (the bridges and the runtime stop cleanly on it and
    /// print their counters), wait up to 3 s for the child, then make sure. The group is the
    /// child's: `spawn` made it a group leader. Before reading a failed test's logs, so they
    /// end with what each process saw.
    pub fn stop(&mut self) {
        use rustix::process::{kill_process_group, Pid, Signal};
        if self.0.try_wait().ok().flatten().is_some() {
            return;
        }
        if let Some(pgid) = Pid::from_raw(self.0.id() as i32) {
            let _ = kill_process_group(pgid, Signal::TERM);
            for _ in 0..30 {
                if self.0.try_wait().ok().flatten().is_some() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            let _ = kill_process_group(pgid, Signal::KILL);
        }
        let _ = self.0.wait();
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        self.stop();
    }
}

pub fn spawn(cmd: &mut Command, log: &Path) -> Reaped {
    use std::os::unix::process::CommandExt;
    let f = std::fs::File::create(log).unwrap();
    Reaped(cmd.process_group(0).stdin(Stdio::null()).stdout(f.try_clone().unwrap()).stderr(f).spawn().unwrap_or_else(|e| panic!("{cmd:?}: {e}")))
}
