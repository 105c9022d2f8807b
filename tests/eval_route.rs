//! What `e2enav eval` adds with the route layer, through the real processes: on BARN-like
//! worlds a table per difficulty quintile (printed and in eval.json), and for every learned
//! (policy, world) a PNG of the route layer at work; with `--route-map world` the world's map
//! exported and planned on.

mod common;
use common::*;

use std::path::Path;
use std::process::Command;

/// Pixels of exactly this colour.
fn count(img: &image::RgbImage, rgb: [u8; 3]) -> usize {
    img.pixels().filter(|p| p.0 == rgb).count()
}

/// Pixels within `tol` of this colour in every channel.
fn near(img: &image::RgbImage, rgb: [u8; 3], tol: i32) -> usize {
    img.pixels().filter(|p| p.0.iter().zip(rgb).all(|(a, b)| (*a as i32 - b as i32).abs() <= tol)).count()
}

/// The route picture: written, an image of the world's proportions, showing the plans
/// (orange: the newest bold, older ones faint), the driven path (blue) and the subgoals
/// (purple).
fn check_picture(png: &Path) -> image::RgbImage {
    assert!(png.is_file(), "{} missing", png.display());
    let img = image::open(png).unwrap_or_else(|e| panic!("{}: {e}", png.display())).to_rgb8();
    assert!(img.width() >= 1000 && img.height() >= 260, "{}×{}", img.width(), img.height());
    let plans = count(&img, [235, 120, 20]) + near(&img, [249, 214, 185], 3);
    let (path, sub) = (count(&img, [20, 110, 220]), count(&img, [160, 40, 170]));
    assert!(plans > 300 && path > 100 && sub > 20, "{}: plans {plans}, path {path}, subgoal {sub} pixels", png.display());
    img
}

fn eval(args: &[&str], out: &Path) -> String {
    let o = Command::new(workspace_bin("e2enav")).args(["eval", "--config"]).arg(repo().join("config/runtime.toml")).args(["--policies", "cnn_lstm", "--guards", "on", "--episodes", "1", "--parallel", "1"]).args(args).arg("--out").arg(out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn barn_like_worlds_get_a_quintile_table_and_route_pictures() {
    let dir = temp_dir("eval_route_barn");
    let set = dir.join("set");
    let o = Command::new(workspace_bin("sim_bridge")).args(["barn-like", "--count", "5", "--seed", "1000", "--threads", "1", "--out"]).arg(&set).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Two worlds of the set, with their quintiles as metrics.csv gives them.
    let csv = std::fs::read_to_string(set.join("metrics.csv")).unwrap();
    let quintile = |file: &str| csv.lines().find(|l| l.starts_with(file)).and_then(|l| l.rsplit(',').next()).unwrap().parse::<u64>().unwrap();
    let (a, b) = ("barn_like_1000_0", "barn_like_1000_1");
    let worlds = format!("{},{}", set.join(format!("{a}.toml")).display(), set.join(format!("{b}.toml")).display());
    let out = dir.join("out");
    let stdout = eval(&["--route", "--worlds", &worlds], &out);
    assert!(stdout.contains("by difficulty quintile"), "{stdout}");
    let cells: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap();
    let family = cells.iter().find(|c| c["world"] == "family(2)").expect("a merged row");
    let rows = family["by_difficulty"].as_array().expect("the table in the JSON");
    let mut got: Vec<u64> = rows.iter().map(|r| r["quintile"].as_u64().unwrap()).collect();
    let mut want = vec![quintile(&format!("{a}.toml")), quintile(&format!("{b}.toml"))];
    want.sort();
    want.dedup();
    got.sort();
    assert_eq!(got, want);
    assert_eq!(rows.iter().map(|r| r["episodes"].as_u64().unwrap()).sum::<u64>(), 2);
    assert!(rows.iter().all(|r| r["policy"] == "cnn_lstm" && r["success_rate"].is_f64() && r["barn_score"].is_f64()));
    for w in [a, b] {
        check_picture(&out.join(format!("route_cnn_lstm_guarded_{w}.png")));
    }
}

#[test]
fn route_map_world_exports_the_map_and_pictures_it() {
    let dir = temp_dir("eval_route_map");
    let world = dir.join("hall.toml");
    // A 10 × 5 m hall with a wall the robot must go round (the goal 4 m away, behind it).
    std::fs::write(&world, "name = \"hall\"\nsize = [10.0, 5.0]\ntime_limit_s = 200.0\n[[wall]]\nfrom = [0.0, 2.5]\nto = [7.0, 2.5]\n[[task]]\nstart = [1.0, 1.2, 0.0]\ngoal = [3.0, 3.8, 3.14159]\n").unwrap();
    let out = dir.join("out");
    let stdout = eval(&["--route-map", "world", "--worlds", world.to_str().unwrap()], &out);
    assert!(!stdout.contains("by difficulty quintile"), "no BARN-like world here");
    assert!(out.join("maps/hall.yaml").is_file() && out.join("maps/hall.pgm").is_file(), "the exported map");
    let cells: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).unwrap()).unwrap();
    assert_eq!(cells[0]["success_rate"], 1.0, "round the wall on the map: {}", cells[0]["rows"]);
    let img = check_picture(&out.join("route_cnn_lstm_guarded_hall.png"));
    // The prior map's cells, translucent blue over the grey walls.
    assert!(near(&img, [98, 128, 173], 4) > 500, "{} prior-map pixels", near(&img, [98, 128, 173], 4));
}
