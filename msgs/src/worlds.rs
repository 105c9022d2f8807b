//! The worlds under `config/worlds/`, by role, and where the bundled configuration lies.
//! Defined once here and used by the simulator's data collection and by the evaluation.
//!
//! - **train**: demonstrations are collected here (the eight of the shipped models'
//!   demonstrations, `train`; and the narrow-passage worlds of `make_train_worlds.py`,
//!   `train_narrow`: narrow doors, dead ends, dense clutter, drawn by generators of their own so
//!   the test family stays unseen);
//! - **tune**: anything looked at while choosing guards, thresholds, checkpoints or training
//!   settings (`eval1` is also the training's validation split, `eval2` became a tune world
//!   when the escape-turn guard was designed from its failures);
//! - **test**: a family of kinds the training worlds lack, reported once per change and never
//!   tuned on;
//! - **tune look-alikes** (role tune): test kinds remade by the test family's generator with
//!   other seeds (`config/worlds/make_test_worlds.py`), so a kind the policies fail on can be
//!   studied and tuned for without looking at its test world. Not in `tune`, whose figures
//!   (eval1 + eval2) go back many stops; `--worlds tune_lookalikes` expands to them.

pub const TRAIN_WORLDS: [&str; 8] = ["rooms_a", "rooms_b", "corridor_a", "corridor_b", "clutter_a", "clutter_b", "office", "warehouse_map"];
/// Narrow-passage training worlds (role train; expanded by `train_narrow`, not by `train`, which
/// stays the world set of the shipped demonstrations `sim_bridge collect` draws by default).
pub const TRAIN_NARROW_WORLDS: [&str; 7] = ["train_doors_a", "train_doors_b", "train_doors_c", "train_deadends_a", "train_deadends_b", "train_dense_a", "train_dense_b"];
pub const TUNE_WORLDS: [&str; 2] = ["eval1", "eval2"];
/// Tune look-alikes of test kinds (role tune; expanded by `tune_lookalikes`, not by `tune`).
pub const TUNE_LOOKALIKE_WORLDS: [&str; 5] = ["tune_doorways", "tune_posts", "tune_deadends", "tune_deadends_b", "tune_deadends_c"];
pub const TEST_WORLDS: [&str; 6] = ["test_doorways", "test_posts", "test_cylinders", "test_deadends", "test_hall", "test_map"];
/// The tune world that is the training's validation split.
pub const VALIDATION_WORLD: &str = "eval1";

/// Expand the role names `train`, `train_narrow`, `tune`, `tune_lookalikes` and `test` in a world list (other entries are kept:
/// world names or paths to world files).
pub fn expand(worlds: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    for w in worlds {
        match w.as_str() {
            "train" => out.extend(TRAIN_WORLDS.iter().map(|s| s.to_string())),
            "train_narrow" => out.extend(TRAIN_NARROW_WORLDS.iter().map(|s| s.to_string())),
            "tune" => out.extend(TUNE_WORLDS.iter().map(|s| s.to_string())),
            "tune_lookalikes" => out.extend(TUNE_LOOKALIKE_WORLDS.iter().map(|s| s.to_string())),
            "test" => out.extend(TEST_WORLDS.iter().map(|s| s.to_string())),
            other => out.push(other.to_string()),
        }
    }
    out
}

/// The bundled `config/` folder, found relative to the running binary: the first ancestor of
/// the executable's folder (up to four levels: `target/release/deps/` of a checkout, or an
/// install prefix) that holds `config/runtime.toml`. Never a path baked in at build time.
pub fn bundled_config_dir() -> Option<std::path::PathBuf> {
    let exe = std::env::current_exe().ok()?;
    exe.ancestors().skip(1).take(5).map(|d| d.join("config")).find(|c| c.join("runtime.toml").is_file())
}

/// Where world files are looked up by name: `$E2ENAV_WORLDS`, else `worlds/` of the bundled
/// config (see [`bundled_config_dir`]).
pub fn default_worlds_dir() -> Option<std::path::PathBuf> {
    match std::env::var_os("E2ENAV_WORLDS") {
        Some(d) => Some(d.into()),
        None => bundled_config_dir().map(|c| c.join("worlds")),
    }
}

/// Seeds of generated BARN-like sets (`sim_bridge barn-like --seed S`; world `barn_like_<S>_<i>`):
/// training (demonstrations, DAgger rollouts) …
pub const BARN_LIKE_TRAIN_SEEDS: std::ops::RangeInclusive<u64> = 0..=999;
/// … tuning …
pub const BARN_LIKE_TUNE_SEEDS: std::ops::RangeInclusive<u64> = 1000..=1999;
/// … and testing (reported, never tuned on).
pub const BARN_LIKE_TEST_SEEDS: std::ops::RangeInclusive<u64> = 2000..=2999;

/// The role of a shipped world, or of a generated BARN-like world by its seed; `None` for any
/// other world.
pub fn role(name: &str) -> Option<&'static str> {
    if let Some(seed) = name.strip_prefix("barn_like_").and_then(|r| r.split('_').next()).and_then(|s| s.parse::<u64>().ok()) {
        return [(&BARN_LIKE_TRAIN_SEEDS, "train"), (&BARN_LIKE_TUNE_SEEDS, "tune"), (&BARN_LIKE_TEST_SEEDS, "test")].into_iter().find(|(r, _)| r.contains(&seed)).map(|(_, role)| role);
    }
    if TRAIN_WORLDS.contains(&name) || TRAIN_NARROW_WORLDS.contains(&name) {
        Some("train")
    } else if TUNE_WORLDS.contains(&name) || TUNE_LOOKALIKE_WORLDS.contains(&name) {
        Some("tune")
    } else if TEST_WORLDS.contains(&name) {
        Some("test")
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn barn_like_worlds_take_their_role_from_the_seed() {
        assert_eq!(role("barn_like_7_3"), Some("train"));
        assert_eq!(role("barn_like_1000_0"), Some("tune"));
        assert_eq!(role("barn_like_2999_299"), Some("test"));
        assert_eq!(role("barn_like_5000_1"), None);
        assert_eq!(role("barn_like_x"), None);
    }

    #[test]
    fn roles_are_disjoint_and_expand() {
        for w in TRAIN_WORLDS.iter().chain(&TRAIN_NARROW_WORLDS) {
            assert!(!TUNE_WORLDS.contains(w) && !TEST_WORLDS.contains(w) && !TUNE_LOOKALIKE_WORLDS.contains(w), "{w}");
        }
        assert!(TRAIN_NARROW_WORLDS.iter().all(|w| !TRAIN_WORLDS.contains(w)));
        assert_eq!(expand(&["train_narrow".into()]).len(), 7);
        assert_eq!(role("train_deadends_b"), Some("train"));
        for w in TUNE_WORLDS.iter().chain(&TUNE_LOOKALIKE_WORLDS) {
            assert!(!TEST_WORLDS.contains(w) && !TRAIN_WORLDS.contains(w) && !TRAIN_NARROW_WORLDS.contains(w), "{w}");
        }
        assert_eq!(expand(&["tune_lookalikes".into()]), ["tune_doorways", "tune_posts", "tune_deadends", "tune_deadends_b", "tune_deadends_c"]);
        assert_eq!(role("tune_deadends"), Some("tune"));
        assert_eq!(expand(&["test".into(), "x.toml".into()]).len(), 7);
        assert_eq!(role("test_map"), Some("test"));
        assert_eq!(role("eval2"), Some("tune"));
        assert_eq!(role("mine"), None);
    }

    #[test]
    fn every_listed_world_has_a_file() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/worlds");
        assert_eq!(bundled_config_dir().map(|d| d.canonicalize().unwrap()), Some(dir.parent().unwrap().canonicalize().unwrap()), "found from the test binary's place in target/");
        for w in TRAIN_WORLDS.iter().chain(&TRAIN_NARROW_WORLDS).chain(&TUNE_WORLDS).chain(&TUNE_LOOKALIKE_WORLDS).chain(&TEST_WORLDS) {
            assert!(dir.join(format!("{w}.toml")).is_file(), "{w}");
        }
    }
}
