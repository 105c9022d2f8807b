//! Evaluation results by world difficulty: for BARN-like worlds (`sim_bridge barn-like`),
//! success, collision and BARN score per policy and guards setting per difficulty quintile.
//!
//! **Difficulty measure.** The generator's combined difficulty from the set's `metrics.csv`
//! (beside the world files): the mean of the percentile ranks of BARN's five metrics (Perille
//! et al. 2020: distance to the closest obstacle, average visibility, dispersion,
//! characteristic dimension, tortuosity; each oriented so that larger is harder) over the whole
//! generated set, and its quintile there (1 = the easiest fifth). The quintiles are the set's,
//! not the evaluated subset's, so runs on different subsets of one set compare bin for bin.
//! BARN itself fitted a difficulty model to planners' results; we have none, so this is our
//! choice (`sim_bridge/src/barn_like.rs` says more).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::tools::eval::{metrics, world_name, EvalError, Metrics};

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{path}: {message}")]
    MetricsFile { path: PathBuf, message: String },
    #[error(transparent)]
    World(#[from] EvalError),
}

/// A world's difficulty as its set's `metrics.csv` gives it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Difficulty {
    /// The world file's name (`barn_like_1000_0.toml`).
    pub file: String,
    /// Combined difficulty in [0, 1] (mean percentile rank of the five metrics).
    pub difficulty: f64,
    #[serde(rename = "difficulty_rank")]
    pub rank: usize,
    #[serde(rename = "difficulty_quintile")]
    pub quintile: usize,
}

/// The difficulty of each world file among `worlds` that has a `metrics.csv` beside it, by
/// world name (its `name` field, as episode reports carry it). Worlds given by name, or without a `metrics.csv`, are left out; a
/// `metrics.csv` that cannot be read or lacks one of its worlds is an error naming it.
/// A world given by name is looked up as `<worlds_dir>/<name>.toml` (as sim_bridge finds it).
pub fn difficulties(worlds: &[String], worlds_dir: Option<&Path>) -> Result<BTreeMap<String, Difficulty>, ReportError> {
    let mut sets: BTreeMap<PathBuf, Vec<Difficulty>> = BTreeMap::new();
    let mut out = BTreeMap::new();
    for w in worlds {
        let by_name = worlds_dir.filter(|_| !Path::new(w).is_file()).map(|d| d.join(format!("{w}.toml")));
        let p = by_name.as_deref().unwrap_or(Path::new(w));
        let (Some(file), Some(dir)) = (p.file_name().and_then(|f| f.to_str()), p.parent()) else { continue };
        let csv = dir.join("metrics.csv");
        if !p.is_file() || !csv.is_file() {
            continue;
        }
        if !sets.contains_key(&csv) {
            let rows = read_metrics(&csv)?;
            sets.insert(csv.clone(), rows);
        }
        let row = sets[&csv].iter().find(|r| r.file == file).ok_or_else(|| ReportError::MetricsFile { path: csv.clone(), message: format!("no row for {file} (expected one per world file of the set)") })?;
        // keyed as the evaluation names its cells (`world_name` of the argument)
        out.insert(world_name(w)?, row.clone());
    }
    Ok(out)
}

fn read_metrics(path: &Path) -> Result<Vec<Difficulty>, ReportError> {
    let err = |message: String| ReportError::MetricsFile { path: path.to_path_buf(), message };
    let mut reader = csv::Reader::from_path(path).map_err(|e| err(e.to_string()))?;
    let mut rows = Vec::new();
    for (i, r) in reader.deserialize::<Difficulty>().enumerate() {
        let r = r.map_err(|e| err(format!("row {}: {e} (expected the columns file, difficulty, difficulty_rank, difficulty_quintile as `sim_bridge barn-like` writes them)", i + 1)))?;
        if !(1..=5).contains(&r.quintile) || !(0.0..=1.0).contains(&r.difficulty) {
            return Err(err(format!("row {} ({}): difficulty {} and quintile {}, expected [0, 1] and 1 to 5", i + 1, r.file, r.difficulty, r.quintile)));
        }
        rows.push(r);
    }
    Ok(rows)
}

/// One (policy, guards, quintile) cell of the table.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct QuintileRow {
    pub policy: String,
    pub guards: bool,
    /// 1 = easiest fifth of the set.
    pub quintile: usize,
    /// The evaluated worlds' combined difficulty, lowest and highest.
    pub difficulty: [f64; 2],
    pub worlds: usize,
    pub episodes: usize,
    pub success_rate: f64,
    pub collision_rate: f64,
    /// Mean BARN score per episode (`eval::barn_score`).
    pub barn_score: f64,
}

/// Per (policy, guards) cell of `cells` (one world each), its episodes grouped by their
/// world's quintile: rows in the order of the cells, then of the quintiles. `by_world` maps
/// world names (`EpisodeReport::world`) to difficulties; episodes of other worlds are left out.
pub fn by_quintile(cells: &[&Metrics], by_world: &BTreeMap<String, Difficulty>) -> Vec<QuintileRow> {
    let mut keys: Vec<(String, bool)> = Vec::new();
    for c in cells {
        if !keys.contains(&(c.policy.clone(), c.guards)) {
            keys.push((c.policy.clone(), c.guards));
        }
    }
    let mut out = Vec::new();
    for (policy, guards) in keys {
        // Per quintile: its episodes, their worlds' difficulties, the worlds.
        #[derive(Default)]
        struct Group<'a> {
            rows: Vec<crate::tools::eval::EpisodeReport>,
            diffs: Vec<f64>,
            worlds: Vec<&'a str>,
        }
        let mut groups: BTreeMap<usize, Group> = BTreeMap::new();
        for c in cells.iter().filter(|c| c.policy == policy && c.guards == guards) {
            for r in &c.rows {
                let Some(d) = by_world.get(&r.world) else { continue };
                let g = groups.entry(d.quintile).or_default();
                g.rows.push(r.clone());
                g.diffs.push(d.difficulty);
                if !g.worlds.contains(&r.world.as_str()) {
                    g.worlds.push(&r.world);
                }
            }
        }
        for (quintile, Group { rows, diffs, worlds }) in groups {
            let m = metrics(&policy, guards, &format!("quintile {quintile}"), rows, BTreeMap::new(), 0.0);
            let lo = diffs.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = diffs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            out.push(QuintileRow { policy: policy.clone(), guards, quintile, difficulty: [lo, hi], worlds: worlds.len(), episodes: m.episodes, success_rate: m.success_rate, collision_rate: m.collision_rate, barn_score: m.barn_score });
        }
    }
    out
}

/// The table as printed by `e2enav eval`.
pub fn quintile_table(rows: &[QuintileRow]) -> String {
    let mut s = format!("{:<9} {:<6} {:>8} {:>13} {:>6} {:>5} {:>7} {:>7} {:>6}\n", "policy", "guards", "quintile", "difficulty", "worlds", "eps", "success", "collide", "barn");
    for r in rows {
        let guards = if r.policy == "expert" { "-" } else if r.guards { "on" } else { "off" };
        s += &format!(
            "{:<9} {:<6} {:>8} {:>13} {:>6} {:>5} {:>7.3} {:>7.3} {:>6.3}\n",
            r.policy,
            guards,
            r.quintile,
            format!("{:.2}–{:.2}", r.difficulty[0], r.difficulty[1]),
            r.worlds,
            r.episodes,
            r.success_rate,
            r.collision_rate,
            r.barn_score
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tools::eval::EpisodeReport;

    fn row(world: &str, outcome: &str) -> EpisodeReport {
        EpisodeReport { world: world.into(), steps: 100, grid_path_m: 10.4, sum_abs_dw: 0.0, ..crate::tools::eval::tests::row(outcome, 91.0, 10.5, 10.0) }
    }

    fn set_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("e2enav_eval_report_{tag}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn difficulties_come_from_the_sets_metrics_csv() {
        let d = set_dir("csv");
        // The columns as `sim_bridge barn-like` writes them (some left out: only these four are read).
        std::fs::write(d.join("metrics.csv"), "file,fill,tortuosity,difficulty,difficulty_rank,difficulty_quintile\na.toml,0.2,1.01,0.1000,1,1\nb.toml,0.3,1.2,0.9000,5,5\n").unwrap();
        for f in ["a", "b", "c"] {
            std::fs::write(d.join(format!("{f}.toml")), format!("name = \"world_{f}\"\n")).unwrap();
        }
        let worlds: Vec<String> = ["a.toml", "b.toml"].iter().map(|f| d.join(f).display().to_string()).chain(["eval2".to_string()]).collect();
        let got = difficulties(&worlds, None).unwrap();
        assert_eq!(got.len(), 2, "a world by name has none");
        // By name in the set's directory (`--worlds-dir`), as sim_bridge looks it up.
        let by_name = difficulties(&["a".to_string(), "eval2".to_string()], Some(&d)).unwrap();
        assert_eq!(by_name.keys().collect::<Vec<_>>(), ["a"]);
        assert_eq!(got["world_b"], Difficulty { file: "b.toml".into(), difficulty: 0.9, rank: 5, quintile: 5 });
        // A world of the set without a row, and a broken file, are errors naming the file.
        let e = difficulties(&[d.join("c.toml").display().to_string()], None).unwrap_err().to_string();
        assert!(e.contains("metrics.csv") && e.contains("no row for c.toml"), "{e}");
        std::fs::write(d.join("metrics.csv"), "file,difficulty,difficulty_rank,difficulty_quintile\na.toml,0.1,1,9\n").unwrap();
        let e = difficulties(&worlds[..1], None).unwrap_err().to_string();
        assert!(e.contains("metrics.csv") && e.contains("quintile 9"), "{e}");
        std::fs::write(d.join("metrics.csv"), "file,difficulty\na.toml,hard\n").unwrap();
        let e = difficulties(&worlds[..1], None).unwrap_err().to_string();
        assert!(e.contains("metrics.csv") && e.contains("row 1"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn episodes_are_grouped_by_their_worlds_quintile_per_policy_and_guards() {
        let diff = |file: &str, d: f64, q: usize| (file.to_string(), Difficulty { file: format!("{file}.toml"), difficulty: d, rank: 0, quintile: q });
        let by_world: BTreeMap<String, Difficulty> = [diff("easy1", 0.1, 1), diff("easy2", 0.15, 1), diff("hard", 0.9, 5)].into_iter().collect();
        let cell = |policy: &str, guards: bool, world: &str, outcomes: &[&str]| metrics(policy, guards, world, outcomes.iter().map(|o| row(world, o)).collect(), BTreeMap::new(), 1.0);
        let cells = [
            cell("cnn_lstm", true, "easy1", &["success"]),
            cell("cnn_lstm", true, "easy2", &["collision"]),
            cell("cnn_lstm", true, "hard", &["success", "no_progress"]),
            cell("cnn_lstm", false, "easy1", &["collision"]),
            cell("cnn_lstm", true, "eval2", &["success"]),
        ];
        let refs: Vec<&Metrics> = cells.iter().collect();
        let rows = by_quintile(&refs, &by_world);
        let key: Vec<(bool, usize, usize, usize)> = rows.iter().map(|r| (r.guards, r.quintile, r.worlds, r.episodes)).collect();
        assert_eq!(key, vec![(true, 1, 2, 2), (true, 5, 1, 2), (false, 1, 1, 1)], "eval2 has no difficulty");
        assert_eq!((rows[0].success_rate, rows[0].collision_rate, rows[0].difficulty), (0.5, 0.5, [0.1, 0.15]));
        // BARN score: OT = 10 m / 0.22 m/s = 45.5 s, AT = 91 s lies in [2·OT, 8·OT] → OT/AT = 0.5;
        // one of two episodes succeeded.
        assert!((rows[1].barn_score - 0.25).abs() < 1e-3, "{}", rows[1].barn_score);
        assert_eq!(rows[2].collision_rate, 1.0);
        let t = quintile_table(&rows);
        assert_eq!(t.lines().count(), 4);
        assert!(t.lines().nth(2).unwrap().contains("0.90–0.90") && t.lines().nth(3).unwrap().contains("off"), "{t}");
    }
}
