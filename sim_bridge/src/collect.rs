//! Expert runs without IPC: data collection and the expert's own closed-loop evaluation.
//! Work is split per world over threads; results are merged in world order, so the output
//! does not depend on the thread count.

use e2enav_msgs::frames::goal_in_robot_frame;
use indicatif::ProgressBar;
use rayon::prelude::*;

use crate::dataset::{frame_flags, Frames};
use crate::sim::{run_expert_episode, EpisodeReport, Observation, Sim, SimConfig, SimError};
use crate::world::WorldSpec;

/// The seed of one split's random stream: the run's seed mixed with a hash (FNV-1a) of the
/// split's name, so every split draws its own episodes whatever the names' lengths.
pub fn split_seed(seed: u64, split: &str) -> u64 {
    // The same pair mixer that gives each (seed, episode) its own stream.
    crate::sim::mix_name(seed, split)
}

/// One dataset frame: the observation, the expert's command for it (the label) and the
/// frame's flags. The one definition for demonstrations (`collect`) and DAgger rollouts
/// (`serve --dagger-out`), so both write the same format. `goal_input` is the relative goal
/// written for the frame when it is not the episode's goal (a DAgger label toward the goal the
/// runtime fed its policy).
pub fn record_frame(frames: &mut Frames, obs: &Observation, goal_input: Option<[f32; 3]>, cmd: (f64, f64), sim: &Sim, episode_id: i32, world_id: u8) {
    let flags = frame_flags(cmd.1, sim.step, Sim::min_range(&obs.ranges, &sim.cfg.lidar), sim.hard);
    let g = goal_input.unwrap_or_else(|| goal_in_robot_frame((obs.state.x, obs.state.y, obs.state.theta), obs.goal).map(|x| x as f32));
    let velocity = [obs.state.v as f32, obs.state.w as f32];
    frames.push(&obs.ranges, g, [cmd.0 as f32, cmd.1 as f32], velocity, episode_id, sim.step as i32, obs.sim_time as f32, world_id, flags);
}

/// Run `f` for each item on a pool of `threads` threads (rayon); results come back in item
/// order, so the output does not depend on the thread count.
pub(crate) fn par_map<T: Sync, R: Send>(items: &[T], threads: usize, f: impl Fn(usize, &T) -> R + Sync + Send) -> Vec<R> {
    match rayon::ThreadPoolBuilder::new().num_threads(threads.max(1)).build() {
        Ok(pool) => pool.install(|| items.par_iter().enumerate().map(|(i, t)| f(i, t)).collect()),
        // No threads to be had: the same work, serially.
        Err(_) => items.iter().enumerate().map(|(i, t)| f(i, t)).collect(),
    }
}

/// Record expert demonstrations: about `frames_per_world` frames from each world (whole
/// episodes). `world_ids[i]` is the index stored in `world.npy` for `worlds[i]`. An error when a
/// world has no episode to give (too small for the asked goal distances, an unreachable task).
pub fn collect(worlds: &[WorldSpec], world_ids: &[u8], frames_per_world: usize, cfg: SimConfig, threads: usize, bar: &ProgressBar) -> Result<(Frames, Vec<EpisodeReport>), SimError> {
    let parts = par_map(worlds, threads, |i, spec| {
        let mut sim = Sim::new(spec.clone(), SimConfig { seed: cfg.seed.wrapping_add(1000 * i as u64), ..cfg });
        let mut frames = Frames::default();
        let mut reports = Vec::new();
        let mut ep = 0u64;
        while frames.len() < frames_per_world {
            let before = frames.len();
            let episode_id = (i as i32) * 1_000_000 + ep as i32;
            let r = run_expert_episode(&mut sim, ep, |obs, cmd, sim| record_frame(&mut frames, obs, None, cmd, sim, episode_id, world_ids[i]))?;
            bar.inc((frames.len() - before) as u64);
            reports.push(r);
            ep += 1;
        }
        Ok((frames, reports))
    });
    let mut frames = Frames::default();
    let mut reports = Vec::new();
    for part in parts {
        let (f, r) = part?;
        frames.append(f);
        reports.extend(r);
    }
    Ok((frames, reports))
}

/// The expert's closed-loop results: `episodes` seeded episodes on one world.
pub fn evaluate_expert(spec: &WorldSpec, episodes: u64, cfg: SimConfig, threads: usize, bar: &ProgressBar) -> Result<Vec<EpisodeReport>, SimError> {
    // Episodes depend only on (seed, index), so chunks can run on any thread.
    let chunks: Vec<(u64, u64)> = (0..episodes).step_by(25).map(|s| (s, (s + 25).min(episodes))).collect();
    par_map(&chunks, threads, |_, &(a, b)| {
        let mut sim = Sim::new(spec.clone(), cfg);
        (a..b)
            .map(|ep| {
                let r = run_expert_episode(&mut sim, ep, |_, _, _| {});
                bar.inc(1);
                r
            })
            .collect::<Result<Vec<_>, _>>()
    })
    .into_iter()
    .collect::<Result<Vec<_>, _>>()
    .map(|chunks| chunks.into_iter().flatten().collect())
}

pub use e2enav_msgs::files::{summarize, Summary};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::{load_world, default_world_dir};

    #[test]
    fn each_split_has_its_own_random_stream() {
        // "train", "eval1" and "eval2" all have 5 letters: the old seed (from the name's length)
        // gave eval1 and eval2 the same stream.
        let seeds: Vec<u64> = ["train", "eval1", "eval2"].iter().map(|s| split_seed(1, s)).collect();
        assert!(seeds[0] != seeds[1] && seeds[1] != seeds[2] && seeds[0] != seeds[2], "{seeds:?}");
        assert_eq!(split_seed(1, "eval1"), split_seed(1, "eval1"));
        assert_ne!(split_seed(1, "eval1"), split_seed(2, "eval1"));
        // The streams differ in what they draw: the same world, two splits' seeds, other episodes.
        let spec = load_world("eval1", &default_world_dir().unwrap()).unwrap();
        let starts = |seed| {
            let mut sim = Sim::new(spec.clone(), SimConfig { seed, ..SimConfig::default() });
            (0..3).map(|i| {
                sim.reset(i).unwrap();
                (sim.start.x, sim.start.y, sim.goal)
            }).collect::<Vec<_>>()
        };
        let (a, b) = (starts(split_seed(1, "eval1")), starts(split_seed(1, "eval2")));
        assert!(a.iter().zip(&b).all(|(x, y)| x != y), "{a:?} vs {b:?}");
    }
}
