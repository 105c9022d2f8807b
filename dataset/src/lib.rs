//! Demonstration datasets: frames recorded at 5 Hz while an expert drives (the simulator's
//! DWA + A* in `sim_bridge collect` and DAgger rollouts, or whatever drives a ROS 2 robot in
//! `e2enav-ros2 record-demo`).
//!
//! One directory per split (`train/`, `eval1/`, `eval2/`), each holding NPY arrays that
//! numpy reads directly (the training format) and, optionally, the thesis's CSV layout
//! (`targets.csv`, `commands.csv`, `lidar.csv`, one row per frame). See the README.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use e2enav_msgs::wire::BEAMS;

/// Frame flags (bit set in `flags.npy`).
pub const FLAG_HARD_TURN: u8 = 1;
pub const FLAG_STARTUP: u8 = 2;
pub const FLAG_NEAR_OBSTACLE: u8 = 4;
pub const FLAG_HARD_EPISODE: u8 = 8;

/// |ω| at or above which a frame counts as a hard manoeuvre (rad/s).
pub const HARD_TURN_OMEGA: f64 = 0.8;
/// Frames before this index are start-up frames (the LSTM window is not yet full).
pub const STARTUP_FRAMES: u32 = 8;
/// A valid return closer than this is "near an obstacle" (m).
pub const NEAR_OBSTACLE_M: f64 = 0.35;

/// The flags of one frame: the same rule for every writer.
pub fn frame_flags(omega: f64, step: u64, min_range: f64, hard_episode: bool) -> u8 {
    let mut flags = 0;
    if omega.abs() >= HARD_TURN_OMEGA {
        flags |= FLAG_HARD_TURN;
    }
    if step < STARTUP_FRAMES as u64 {
        flags |= FLAG_STARTUP;
    }
    if min_range < NEAR_OBSTACLE_M {
        flags |= FLAG_NEAR_OBSTACLE;
    }
    if hard_episode {
        flags |= FLAG_HARD_EPISODE;
    }
    flags
}

/// The nearest valid return (finite, inside `[range_min, range_max]`), `inf` when none.
pub fn min_valid_range(ranges: &[f32], range_min: f64, range_max: f64) -> f64 {
    ranges.iter().filter(|r| r.is_finite() && **r as f64 >= range_min && **r as f64 <= range_max).fold(f64::INFINITY, |m, &r| m.min(r as f64))
}

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("cannot write {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
}

/// Column-wise frame storage for one split.
#[derive(Debug, Default, Clone)]
pub struct Frames {
    pub lidar: Vec<f32>,
    pub goal: Vec<f32>,
    pub cmd: Vec<f32>,
    /// The robot's measured (v, ω) at the frame's scan (odometry's twist; the simulator's
    /// state): what it was doing when the label was given, `velocity.npy` [N,2].
    pub velocity: Vec<f32>,
    pub episode: Vec<i32>,
    pub step: Vec<i32>,
    pub sim_time: Vec<f32>,
    pub world: Vec<u8>,
    pub flags: Vec<u8>,
}

impl Frames {
    pub fn len(&self) -> usize {
        self.episode.len()
    }
    pub fn is_empty(&self) -> bool {
        self.episode.is_empty()
    }

    #[allow(clippy::too_many_arguments)]
    pub fn push(&mut self, ranges: &[f32; BEAMS], goal_robot: [f32; 3], cmd: [f32; 2], velocity: [f32; 2], episode: i32, step: i32, sim_time: f32, world: u8, flags: u8) {
        self.lidar.extend_from_slice(ranges);
        self.goal.extend_from_slice(&goal_robot);
        self.cmd.extend_from_slice(&cmd);
        self.velocity.extend_from_slice(&velocity);
        self.episode.push(episode);
        self.step.push(step);
        self.sim_time.push(sim_time);
        self.world.push(world);
        self.flags.push(flags);
    }

    pub fn append(&mut self, mut o: Frames) {
        self.lidar.append(&mut o.lidar);
        self.goal.append(&mut o.goal);
        self.cmd.append(&mut o.cmd);
        self.velocity.append(&mut o.velocity);
        self.episode.append(&mut o.episode);
        self.step.append(&mut o.step);
        self.sim_time.append(&mut o.sim_time);
        self.world.append(&mut o.world);
        self.flags.append(&mut o.flags);
    }

    /// Share of frames with any of `mask`'s flags set.
    pub fn share(&self, mask: u8) -> f64 {
        if self.is_empty() {
            return 0.0;
        }
        self.flags.iter().filter(|f| **f & mask != 0).count() as f64 / self.len() as f64
    }

    /// Write the NPY arrays (and the CSV layout if `csv`) into `dir`.
    pub fn write(&self, dir: &Path, csv: bool) -> Result<(), DatasetError> {
        let werr = |path: &Path| {
            let path = path.to_path_buf();
            move |source| DatasetError::Write { path: path.clone(), source }
        };
        std::fs::create_dir_all(dir).map_err(werr(dir))?;
        let n = self.len() as u64;
        write_npy(&dir.join("lidar.npy"), &[n, BEAMS as u64], &self.lidar)?;
        write_npy(&dir.join("goal.npy"), &[n, 3], &self.goal)?;
        write_npy(&dir.join("cmd.npy"), &[n, 2], &self.cmd)?;
        write_npy(&dir.join("velocity.npy"), &[n, 2], &self.velocity)?;
        write_npy(&dir.join("episode.npy"), &[n], &self.episode)?;
        write_npy(&dir.join("step.npy"), &[n], &self.step)?;
        write_npy(&dir.join("sim_time.npy"), &[n], &self.sim_time)?;
        write_npy(&dir.join("world.npy"), &[n], &self.world)?;
        write_npy(&dir.join("flags.npy"), &[n], &self.flags)?;
        if csv {
            self.write_csv(dir)?;
        }
        Ok(())
    }

    fn write_csv(&self, dir: &Path) -> Result<(), DatasetError> {
        let open = |name: &str| -> Result<(PathBuf, BufWriter<File>), DatasetError> {
            let p = dir.join(name);
            let f = File::create(&p).map_err(|source| DatasetError::Write { path: p.clone(), source })?;
            Ok((p, BufWriter::with_capacity(1 << 20, f)))
        };
        let (tp, mut t) = open("targets.csv")?;
        let (cp, mut c) = open("commands.csv")?;
        let (lp, mut l) = open("lidar.csv")?;
        let io = |p: &Path| {
            let p = p.to_path_buf();
            move |source| DatasetError::Write { path: p.clone(), source }
        };
        writeln!(t, "x,y,theta").map_err(io(&tp))?;
        writeln!(c, "v,w").map_err(io(&cp))?;
        let header: Vec<String> = (0..BEAMS).map(|i| format!("r{i}")).collect();
        writeln!(l, "{}", header.join(",")).map_err(io(&lp))?;
        let mut line = String::with_capacity(BEAMS * 8);
        for i in 0..self.len() {
            let g = &self.goal[i * 3..i * 3 + 3];
            writeln!(t, "{},{},{}", g[0], g[1], g[2]).map_err(io(&tp))?;
            writeln!(c, "{},{}", self.cmd[i * 2], self.cmd[i * 2 + 1]).map_err(io(&cp))?;
            line.clear();
            for (j, r) in self.lidar[i * BEAMS..(i + 1) * BEAMS].iter().enumerate() {
                if j > 0 {
                    line.push(',');
                }
                use std::fmt::Write as _;
                if r.is_infinite() {
                    line.push_str("inf");
                } else {
                    let _ = write!(line, "{r}");
                }
            }
            writeln!(l, "{line}").map_err(io(&lp))?;
        }
        for (p, w) in [(tp, t), (cp, c), (lp, l)] {
            w.into_inner().map_err(|e| DatasetError::Write { path: p.clone(), source: e.into_error() })?.sync_all().map_err(io(&p))?;
        }
        Ok(())
    }
}

fn write_npy<T: npyz::Serialize + npyz::AutoSerialize + Copy>(path: &Path, shape: &[u64], data: &[T]) -> Result<(), DatasetError> {
    let err = |source| DatasetError::Write { path: path.to_path_buf(), source };
    let f = File::create(path).map_err(err)?;
    use npyz::WriterBuilder;
    let mut w = npyz::WriteOptions::<T>::new().default_dtype().shape(shape).writer(BufWriter::with_capacity(1 << 20, f)).begin_nd().map_err(err)?;
    w.extend(data.iter().copied()).map_err(err)?;
    w.finish().map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_follow_the_documented_thresholds() {
        assert_eq!(frame_flags(0.79, 8, 0.35, false), 0);
        assert_eq!(frame_flags(-0.8, 8, 1.0, false), FLAG_HARD_TURN);
        assert_eq!(frame_flags(0.0, 7, 0.349, true), FLAG_STARTUP | FLAG_NEAR_OBSTACLE | FLAG_HARD_EPISODE);
        let mut r = [f32::INFINITY; BEAMS];
        assert_eq!(min_valid_range(&r, 0.12, 3.5), f64::INFINITY);
        r[0] = 0.1; // below range_min: not a return
        r[1] = 0.5;
        r[2] = 4.0; // beyond range_max
        assert_eq!(min_valid_range(&r, 0.12, 3.5), 0.5f32 as f64);
    }

    #[test]
    fn npy_round_trip_preserves_values_and_inf() {
        let dir = std::env::temp_dir().join(format!("e2enav_ds_{}", std::process::id()));
        let mut f = Frames::default();
        let mut r = [1.5f32; BEAMS];
        r[3] = f32::INFINITY;
        f.push(&r, [1.0, -2.0, 0.5], [0.2, -0.7], [0.0, 0.0], 4, 0, 0.0, 2, FLAG_STARTUP);
        r[4] = 0.25;
        f.push(&r, [0.9, -2.0, 0.4], [0.21, -1.0], [0.18, -0.5], 4, 1, 0.2, 2, FLAG_STARTUP | FLAG_HARD_TURN);
        f.write(&dir, true).unwrap();
        let bytes = std::fs::read(dir.join("lidar.npy")).unwrap();
        let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
        assert_eq!(npy.shape(), &[2, BEAMS as u64]);
        let back: Vec<f32> = npy.into_vec().unwrap();
        assert_eq!(back.len(), 2 * BEAMS);
        assert!(back[3].is_infinite() && back[BEAMS + 4] == 0.25 && back[0] == 1.5);
        let bytes = std::fs::read(dir.join("cmd.npy")).unwrap();
        let cmd: Vec<f32> = npyz::NpyFile::new(&bytes[..]).unwrap().into_vec().unwrap();
        assert_eq!(cmd, vec![0.2, -0.7, 0.21, -1.0]);
        let bytes = std::fs::read(dir.join("velocity.npy")).unwrap();
        let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
        assert_eq!(npy.shape(), &[2, 2]);
        let vel: Vec<f32> = npy.into_vec().unwrap();
        assert_eq!(vel, vec![0.0, 0.0, 0.18, -0.5]);
        let bytes = std::fs::read(dir.join("flags.npy")).unwrap();
        let flags: Vec<u8> = npyz::NpyFile::new(&bytes[..]).unwrap().into_vec().unwrap();
        assert_eq!(flags, vec![2, 3]);
        let lidar_csv = std::fs::read_to_string(dir.join("lidar.csv")).unwrap();
        let rows: Vec<&str> = lidar_csv.lines().collect();
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[1].split(',').nth(3), Some("inf"));
        assert_eq!(std::fs::read_to_string(dir.join("commands.csv")).unwrap(), "v,w\n0.2,-0.7\n0.21,-1\n");
        assert!((f.share(FLAG_HARD_TURN) - 0.5).abs() < 1e-12);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
