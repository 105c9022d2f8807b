//! The bridge's TOML configuration: parsed into a raw serde struct (every key required,
//! unknown keys refused), then validated into [`Config`]. Errors name the file, the field, the
//! value found and what was expected, like the runtime's own config.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;

use crate::scan::Mount;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: `{field}` = {value}: expected {expected}")]
    Invalid { path: PathBuf, field: &'static str, value: String, expected: String },
}

/// `[cmd_vel] kind`: the base's command type, which changed between distributions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CmdVelKind {
    /// `geometry_msgs/msg/Twist` (Humble and earlier).
    Twist,
    /// `geometry_msgs/msg/TwistStamped` (Jazzy and later).
    TwistStamped,
}

/// One topic's reliability: the writer's must be at least what the reader asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    BestEffort,
    Reliable,
}

impl Reliability {
    pub fn name(self) -> &'static str {
        match self {
            Self::BestEffort => "best_effort",
            Self::Reliable => "reliable",
        }
    }
}

/// A validated topic: its ROS name (relative names resolve under `ros_namespace`), QoS.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicConfig {
    pub name: String,
    pub reliability: Reliability,
    pub depth: usize,
}

/// The validated configuration.
#[derive(Debug, Clone)]
pub struct Config {
    /// iceoryx2 namespace of the runtime (`e2enav run --namespace`).
    pub namespace: String,
    /// ROS namespace of the node ("/" or e.g. "/tb3_0").
    pub ros_namespace: String,
    pub node_name: String,
    pub scan: TopicConfig,
    pub odom: TopicConfig,
    pub goal: TopicConfig,
    pub cmd_vel: TopicConfig,
    pub tf: TopicConfig,
    pub tf_static: TopicConfig,
    pub diagnostics: TopicConfig,
    pub cmd_vel_kind: CmdVelKind,
    /// `header.frame_id` of a TwistStamped command.
    pub cmd_vel_frame: String,
    /// No command from the runtime for this long → the bridge sends one zero command.
    pub cmd_timeout: Duration,
    pub odom_frame: String,
    pub map_frame: String,
    pub mount: Mount,
    pub diagnostics_period: Duration,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    namespace: String,
    ros_namespace: String,
    node_name: String,
    topics: RawTopics,
    cmd_vel: RawCmdVel,
    frames: RawFrames,
    lidar: RawLidar,
    diagnostics: RawDiagnostics,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTopic {
    name: String,
    reliability: String,
    depth: i64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTopics {
    scan: RawTopic,
    odom: RawTopic,
    goal: RawTopic,
    cmd_vel: RawTopic,
    tf: RawTopic,
    tf_static: RawTopic,
    diagnostics: RawTopic,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCmdVel {
    kind: String,
    frame_id: String,
    timeout_s: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFrames {
    odom: String,
    map: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLidar {
    yaw_rad: f64,
    x_m: f64,
    y_m: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDiagnostics {
    period_s: f64,
}

impl Config {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
        Self::parse(&text, path)
    }

    /// Parse and validate `text`; `path` only names the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let raw: Raw = toml::from_str(text).map_err(|e| ConfigError::Parse { path: path.to_path_buf(), message: e.to_string() })?;
        let bad = |field: &'static str, value: String, expected: &str| ConfigError::Invalid { path: path.to_path_buf(), field, value, expected: expected.to_string() };

        let ns_ok = !raw.namespace.is_empty() && raw.namespace.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !ns_ok {
            return Err(bad("namespace", format!("{:?}", raw.namespace), "a non-empty iceoryx2 namespace of letters, digits, '_' or '-' (the runtime's `namespace`)"));
        }
        if ros2_client::NodeName::new(&raw.ros_namespace, &raw.node_name).is_err() {
            let field = if raw.ros_namespace.starts_with('/') { "node_name" } else { "ros_namespace" };
            let value = if field == "node_name" { &raw.node_name } else { &raw.ros_namespace };
            return Err(bad(field, format!("{value:?}"), "a ROS namespace starting with '/' (e.g. \"/\" or \"/tb3_0\") and a node name of letters, digits and '_'"));
        }
        let topic = |field: &'static str, reliability_field: &'static str, depth_field: &'static str, t: &RawTopic| -> Result<TopicConfig, ConfigError> {
            if ros2_client::Name::parse(&t.name).is_err() {
                return Err(bad(field, format!("{:?}", t.name), "a ROS topic name: absolute (\"/scan\") or relative to ros_namespace (\"scan\"), letters, digits, '_' and '/'"));
            }
            let reliability = match t.reliability.as_str() {
                "best_effort" => Reliability::BestEffort,
                "reliable" => Reliability::Reliable,
                other => return Err(bad(reliability_field, format!("{other:?}"), "\"best_effort\" or \"reliable\"")),
            };
            if !(1..=1000).contains(&t.depth) {
                return Err(bad(depth_field, t.depth.to_string(), "a history depth from 1 to 1000"));
            }
            Ok(TopicConfig { name: t.name.clone(), reliability, depth: t.depth as usize })
        };
        let t = &raw.topics;
        let cmd_vel_kind = match raw.cmd_vel.kind.as_str() {
            "twist" => CmdVelKind::Twist,
            "twist_stamped" => CmdVelKind::TwistStamped,
            other => return Err(bad("cmd_vel.kind", format!("{other:?}"), "\"twist\" (geometry_msgs/msg/Twist, Humble) or \"twist_stamped\" (geometry_msgs/msg/TwistStamped, Jazzy and later)")),
        };
        let secs = |field: &'static str, v: f64, lo: f64, hi: f64| -> Result<Duration, ConfigError> {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(Duration::from_secs_f64(v))
            } else {
                Err(bad(field, v.to_string(), &format!("seconds from {lo} to {hi}")))
            }
        };
        let frame = |field: &'static str, v: &str| -> Result<String, ConfigError> {
            let f = v.trim_start_matches('/');
            if f.is_empty() || f.chars().any(char::is_whitespace) {
                return Err(bad(field, format!("{v:?}"), "a TF frame name without spaces (e.g. \"odom\")"));
            }
            Ok(f.to_string())
        };
        let l = &raw.lidar;
        if !(l.yaw_rad.is_finite() && l.yaw_rad.abs() <= 2.0 * std::f64::consts::PI) {
            return Err(bad("lidar.yaw_rad", l.yaw_rad.to_string(), "the lidar frame's yaw in the robot frame, radians in [−2π, 2π]"));
        }
        for (field, v) in [("lidar.x_m", l.x_m), ("lidar.y_m", l.y_m)] {
            if !(v.is_finite() && v.abs() <= 1.0) {
                return Err(bad(field, v.to_string(), "the lidar frame's offset from the robot centre, metres in [−1, 1]"));
            }
        }
        let cfg = Config {
            namespace: raw.namespace.clone(),
            ros_namespace: raw.ros_namespace.clone(),
            node_name: raw.node_name.clone(),
            scan: topic("topics.scan.name", "topics.scan.reliability", "topics.scan.depth", &t.scan)?,
            odom: topic("topics.odom.name", "topics.odom.reliability", "topics.odom.depth", &t.odom)?,
            goal: topic("topics.goal.name", "topics.goal.reliability", "topics.goal.depth", &t.goal)?,
            cmd_vel: topic("topics.cmd_vel.name", "topics.cmd_vel.reliability", "topics.cmd_vel.depth", &t.cmd_vel)?,
            tf: topic("topics.tf.name", "topics.tf.reliability", "topics.tf.depth", &t.tf)?,
            tf_static: topic("topics.tf_static.name", "topics.tf_static.reliability", "topics.tf_static.depth", &t.tf_static)?,
            diagnostics: topic("topics.diagnostics.name", "topics.diagnostics.reliability", "topics.diagnostics.depth", &t.diagnostics)?,
            cmd_vel_kind,
            cmd_vel_frame: frame("cmd_vel.frame_id", &raw.cmd_vel.frame_id)?,
            cmd_timeout: secs("cmd_vel.timeout_s", raw.cmd_vel.timeout_s, 0.05, 10.0)?,
            odom_frame: frame("frames.odom", &raw.frames.odom)?,
            map_frame: frame("frames.map", &raw.frames.map)?,
            mount: Mount { yaw: l.yaw_rad, x: l.x_m, y: l.y_m },
            diagnostics_period: secs("diagnostics.period_s", raw.diagnostics.period_s, 0.1, 60.0)?,
        };
        if cfg.odom_frame == cfg.map_frame {
            return Err(bad("frames.map", format!("{:?}", raw.frames.map), "a frame other than frames.odom"));
        }
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = include_str!("../../config/ros2_bridge.toml");

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(text, Path::new("bridge.toml"))
    }

    #[test]
    fn the_shipped_example_is_valid() {
        let c = parse(EXAMPLE).unwrap();
        assert_eq!(c.scan.reliability, Reliability::BestEffort, "LDS drivers publish best effort");
        assert_eq!(c.odom.reliability, Reliability::Reliable);
        assert_eq!(c.cmd_vel.reliability, Reliability::Reliable);
        assert_eq!(c.cmd_vel_kind, CmdVelKind::Twist);
        assert_eq!(c.odom_frame, "odom");
        assert_eq!(c.map_frame, "map");
    }

    #[test]
    fn errors_name_file_field_value_and_expectation() {
        let cases = [
            (("kind = \"twist\"", "kind = \"twist_stmped\""), "cmd_vel.kind", "\"twist_stmped\""),
            (("reliability = \"best_effort\"", "reliability = \"sometimes\""), "topics.scan.reliability", "\"sometimes\""),
            (("yaw_rad = 0.0", "yaw_rad = nan"), "lidar.yaw_rad", "NaN"),
            (("x_m = -0.032", "x_m = 3.0"), "lidar.x_m", "3"),
            (("timeout_s = 0.5", "timeout_s = 0.0"), "cmd_vel.timeout_s", "0"),
            (("name = \"scan\"", "name = \"sc an\""), "topics.scan.name", "\"sc an\""),
            (("map = \"map\"", "map = \"odom\""), "frames.map", "\"odom\""),
        ];
        for ((from, to), field, value) in cases {
            assert!(EXAMPLE.contains(from), "example has {from}");
            let text = EXAMPLE.replacen(from, to, 1);
            let e = parse(&text).unwrap_err();
            let msg = e.to_string();
            assert!(matches!(e, ConfigError::Invalid { .. }), "{msg}");
            assert!(msg.starts_with("bridge.toml: ") && msg.contains(&format!("`{field}` = {value}")) && msg.contains("expected"), "{msg}");
        }
    }

    #[test]
    fn unknown_and_missing_keys_are_refused() {
        let e = parse(&format!("{EXAMPLE}\nextra = 1\n")).unwrap_err().to_string();
        assert!(e.contains("bridge.toml") && e.contains("extra"), "{e}");
        let e = parse(&EXAMPLE.replacen("node_name = \"e2enav_bridge\"", "", 1)).unwrap_err().to_string();
        assert!(e.contains("node_name"), "{e}");
    }
}
