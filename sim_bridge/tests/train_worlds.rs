//! The narrow-passage training worlds (`config/worlds/make_train_worlds.py`, role train via
//! `train_narrow`): the committed files are what the generator writes, and the expert can
//! drive in every one of them, hard starts (near an obstacle, goal behind) included.

use std::path::Path;
use std::process::Command;

use e2enav_msgs::worlds::{expand, role, TRAIN_NARROW_WORLDS};
use sim_bridge::collect::evaluate_expert;
use sim_bridge::sim::SimConfig;
use sim_bridge::world::WorldSpec;

fn worlds_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/worlds")
}

#[test]
fn the_generator_rewrites_the_committed_files_byte_for_byte() {
    let out = std::env::temp_dir().join(format!("e2enav_train_worlds_{}", std::process::id()));
    let run = Command::new("python3").arg(worlds_dir().join("make_train_worlds.py")).arg("--out").arg(&out).output().expect("python3 runs");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for w in TRAIN_NARROW_WORLDS {
        let made = std::fs::read(out.join(format!("{w}.toml"))).unwrap_or_else(|e| panic!("{w}: {e}"));
        let committed = std::fs::read(worlds_dir().join(format!("{w}.toml"))).unwrap();
        assert!(made == committed, "{w}.toml differs from what make_train_worlds.py writes");
    }
    let written = std::fs::read_dir(&out).unwrap().count();
    assert_eq!(written, TRAIN_NARROW_WORLDS.len(), "the generator writes exactly the listed worlds");
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn every_narrow_world_is_a_train_world_the_expert_drives_in() {
    assert_eq!(expand(&["train_narrow".into()]), TRAIN_NARROW_WORLDS);
    for w in TRAIN_NARROW_WORLDS {
        assert_eq!(role(w), Some("train"), "{w}");
        let spec = WorldSpec::load(&worlds_dir().join(format!("{w}.toml"))).unwrap_or_else(|e| panic!("{e}"));
        let mut cfg = SimConfig { seed: 5, ..Default::default() };
        cfg.episode.hard_share = 0.3;
        let reports = evaluate_expert(&spec, 12, cfg, 1, &indicatif::ProgressBar::hidden()).unwrap_or_else(|e| panic!("{w}: {e}"));
        let ok = reports.iter().filter(|r| r.outcome == "success").count();
        let collided = reports.iter().filter(|r| r.outcome == "collision").count();
        assert!(ok >= 11 && collided == 0, "{w}: expert {ok}/12 successes, {collided} collisions");
    }
}
