//! What the bridge's process tests share: where the repository and the workspace's binaries
//! are, and a network namespace for the DDS peers.

use std::path::PathBuf;
use std::process::Command;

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
