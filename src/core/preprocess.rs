//! Preprocessing exactly as in training (`models/e2enav_train/preprocess.py`):
//! invalid ranges → sentinel −1, one scalar z-score for the scan, per-component z-score for
//! the goal (moved into the robot frame by `e2enav_msgs::frames::goal_in_robot_frame`, the
//! same function the data collection uses). All arithmetic on
//! the network side is f32 with the statistics cast to f32 first, as numpy does there.

use serde::Deserialize;

use e2enav_msgs::wire::BEAMS;

/// The scan geometry a model was trained on (`lidar` in the model metadata).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarSpec {
    pub beams: usize,
    pub angle_min: f64,
    pub angle_increment: f64,
    pub range_min: f64,
    pub range_max: f64,
    pub no_return_sentinel: f64,
}

/// Normalisation statistics computed on the training split.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normalization {
    pub lidar_mean: f64,
    pub lidar_std: f64,
    pub goal_mean: [f64; 3],
    pub goal_std: [f64; 3],
    pub cmd_mean: [f64; 2],
    pub cmd_std: [f64; 2],
}

/// The statistics and lidar geometry one model was trained with.
#[derive(Debug, Clone, Copy)]
pub struct Preprocessor {
    range_min: f32,
    range_max: f32,
    sentinel: f32,
    lidar_mean: f32,
    lidar_std: f32,
    goal_mean: [f32; 3],
    goal_std: [f32; 3],
    cmd_mean: [f32; 2],
    cmd_std: [f32; 2],
}

impl Preprocessor {
    pub fn new(lidar: &LidarSpec, n: &Normalization) -> Self {
        let f3 = |a: [f64; 3]| [a[0] as f32, a[1] as f32, a[2] as f32];
        Self {
            range_min: lidar.range_min as f32,
            range_max: lidar.range_max as f32,
            sentinel: lidar.no_return_sentinel as f32,
            lidar_mean: n.lidar_mean as f32,
            lidar_std: n.lidar_std as f32,
            goal_mean: f3(n.goal_mean),
            goal_std: f3(n.goal_std),
            cmd_mean: [n.cmd_mean[0] as f32, n.cmd_mean[1] as f32],
            cmd_std: [n.cmd_std[0] as f32, n.cmd_std[1] as f32],
        }
    }

    /// A beam is valid iff finite and within [range_min, range_max]; anything else (inf,
    /// NaN, 0.0 from the real driver, negative, too far) is "no return".
    #[inline]
    pub fn substitute(&self, r: f32) -> f32 {
        if r.is_finite() && r >= self.range_min && r <= self.range_max {
            r
        } else {
            self.sentinel
        }
    }

    /// Raw ranges → normalised network input.
    pub fn lidar(&self, raw: &[f32; BEAMS], out: &mut [f32; BEAMS]) {
        for (o, &r) in out.iter_mut().zip(raw) {
            *o = (self.substitute(r) - self.lidar_mean) / self.lidar_std;
        }
    }

    /// Goal in the robot frame (x, y, θ) → normalised network input.
    pub fn goal(&self, goal_robot: [f64; 3], out: &mut [f32; 3]) {
        for k in 0..3 {
            out[k] = (goal_robot[k] as f32 - self.goal_mean[k]) / self.goal_std[k];
        }
    }

    /// Measured (v, ω) → normalised network input, with the command's statistics (the same
    /// quantity; `models/e2enav_train/data.py` `prepare`).
    pub fn velocity(&self, v: f64, w: f64, out: &mut [f32; 2]) {
        for (k, x) in [v, w].into_iter().enumerate() {
            out[k] = (x as f32 - self.cmd_mean[k]) / self.cmd_std[k];
        }
    }

    /// Network output → (v, ω) in m/s and rad/s.
    pub fn denormalize(&self, cmd_n: [f32; 2]) -> (f64, f64) {
        ((cmd_n[0] * self.cmd_std[0] + self.cmd_mean[0]) as f64, (cmd_n[1] * self.cmd_std[1] + self.cmd_mean[1]) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_ranges_become_the_sentinel() {
        let l = LidarSpec { beams: 360, angle_min: 0.0, angle_increment: 0.0174533, range_min: 0.12, range_max: 3.5, no_return_sentinel: -1.0 };
        let n = Normalization { lidar_mean: 0.0, lidar_std: 1.0, goal_mean: [0.0; 3], goal_std: [1.0; 3], cmd_mean: [0.0; 2], cmd_std: [1.0; 2] };
        let p = Preprocessor::new(&l, &n);
        for bad in [f32::INFINITY, f32::NEG_INFINITY, f32::NAN, 0.0, -0.5, 0.1, 3.6] {
            assert_eq!(p.substitute(bad), -1.0, "{bad}");
        }
        for ok in [0.12f32, 1.0, 3.5] {
            assert_eq!(p.substitute(ok), ok);
        }
    }
}
