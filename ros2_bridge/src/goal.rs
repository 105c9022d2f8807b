//! Goals from ROS into the runtime's odom frame. Pure: no IPC, no clock.
//!
//! A goal in the odom frame is used as it is; a goal in the map frame is moved into odom with
//! the latest `map → odom` transform from `/tf` or `/tf_static` (re-applied on every send, so
//! a localisation correction moves the goal with it); any other frame is refused with a
//! message naming it. Only the direct `map → odom` edge is read (what AMCL, slam_toolbox and
//! cartographer publish), not a chain of transforms.

use e2enav_msgs::frames::{goal_from_robot_frame, wrap_angle};

use crate::msg::{PoseStamped, TfMessage};

/// A planar pose (x, y, yaw).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose2 {
    /// `self ∘ p`: `p` given in the frame `self` describes.
    pub fn compose(&self, p: &Pose2) -> Pose2 {
        let [x, y, theta] = goal_from_robot_frame((self.x, self.y, self.theta), (p.x, p.y, p.theta));
        Pose2 { x, y, theta }
    }

    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2 { x: -(c * self.x + s * self.y), y: s * self.x - c * self.y, theta: wrap_angle(-self.theta) }
    }

    fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GoalError {
    #[error("goal in frame {frame:?} refused: only goals in {odom:?} (used as they are) or {map:?} (moved into {odom:?} with map → odom from /tf) are accepted")]
    Frame { frame: String, odom: String, map: String },
    #[error("goal refused: its pose is not finite ({x}, {y}, yaw {theta})")]
    NonFinite { x: f64, y: f64, theta: f64 },
}

/// Which frame a goal came in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalFrame {
    Odom,
    Map,
}

/// The goal the bridge holds: as received, with the identity the runtime sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveGoal {
    pub id: u64,
    pub frame: GoalFrame,
    pub pose: Pose2,
    /// `header.stamp` of the message (sec, nanosec): a re-sent identical message keeps the id.
    pub stamp: (i32, u32),
}

/// Goals and the map → odom transform.
#[derive(Debug, Clone)]
pub struct GoalTracker {
    odom: String,
    map: String,
    /// Latest map → odom (odom's pose in the map frame).
    map_to_odom: Option<Pose2>,
    goal: Option<ActiveGoal>,
    next_id: u64,
}

/// A TF frame name as compared: without a leading '/' (tf2 dropped it, old publishers keep it).
fn frame_name(f: &str) -> &str {
    f.trim_start_matches('/')
}

impl GoalTracker {
    pub fn new(odom_frame: &str, map_frame: &str) -> Self {
        Self { odom: frame_name(odom_frame).to_string(), map: frame_name(map_frame).to_string(), map_to_odom: None, goal: None, next_id: 1 }
    }

    /// Take the `map → odom` transform out of a TF message, if it carries one.
    pub fn on_tf(&mut self, tf: &TfMessage) -> bool {
        let mut found = false;
        for t in &tf.transforms {
            if frame_name(&t.header.frame_id) == self.map && frame_name(&t.child_frame_id) == self.odom {
                let p = Pose2 { x: t.transform.translation.x, y: t.transform.translation.y, theta: t.transform.rotation.yaw() };
                if p.is_finite() {
                    self.map_to_odom = Some(p);
                    found = true;
                }
            }
        }
        found
    }

    /// The goal as received (frame, pose and stamp), if any.
    pub fn active(&self) -> Option<ActiveGoal> {
        self.goal
    }

    pub fn map_to_odom(&self) -> Option<Pose2> {
        self.map_to_odom
    }

    /// A new goal message. The same message again (frame, stamp, pose) keeps its id, so a
    /// publisher that repeats its goal does not restart the policy; anything else is a new goal.
    pub fn on_goal(&mut self, msg: &PoseStamped) -> Result<ActiveGoal, GoalError> {
        let frame = frame_name(&msg.header.frame_id);
        let frame = if frame == self.odom {
            GoalFrame::Odom
        } else if frame == self.map {
            GoalFrame::Map
        } else {
            return Err(GoalError::Frame { frame: msg.header.frame_id.clone(), odom: self.odom.clone(), map: self.map.clone() });
        };
        let pose = Pose2 { x: msg.pose.position.x, y: msg.pose.position.y, theta: msg.pose.orientation.yaw() };
        if !pose.is_finite() {
            return Err(GoalError::NonFinite { x: pose.x, y: pose.y, theta: pose.theta });
        }
        let stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec);
        if let Some(g) = self.goal.filter(|g| g.frame == frame && g.pose == pose && g.stamp == stamp) {
            return Ok(g);
        }
        let g = ActiveGoal { id: self.next_id, frame, pose, stamp };
        self.next_id += 1;
        self.goal = Some(g);
        Ok(g)
    }

    /// The active goal in the odom frame with the newest transform (`None`: no goal yet, or a
    /// map goal whose `map → odom` has not arrived yet: it waits, and is sent once it has).
    pub fn goal_in_odom(&self) -> Option<(u64, Pose2)> {
        let g = self.goal?;
        match g.frame {
            GoalFrame::Odom => Some((g.id, g.pose)),
            GoalFrame::Map => self.map_to_odom.map(|t| (g.id, t.inverse().compose(&g.pose))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{Header, Pose, Quaternion, Transform, TransformStamped, Vector3};
    use std::f64::consts::PI;

    fn goal(frame: &str, x: f64, y: f64, yaw: f64, sec: i32) -> PoseStamped {
        PoseStamped {
            header: Header { stamp: crate::msg::Time { sec, nanosec: 0 }, frame_id: frame.into() },
            pose: Pose { position: Vector3 { x, y, z: 0.0 }, orientation: Quaternion::from_yaw(yaw) },
        }
    }

    fn tf(parent: &str, child: &str, x: f64, y: f64, yaw: f64) -> TfMessage {
        TfMessage {
            transforms: vec![TransformStamped {
                header: Header { frame_id: parent.into(), ..Header::default() },
                child_frame_id: child.into(),
                transform: Transform { translation: Vector3 { x, y, z: 0.0 }, rotation: Quaternion::from_yaw(yaw) },
            }],
        }
    }

    #[test]
    fn an_odom_goal_is_used_as_it_is() {
        let mut t = GoalTracker::new("odom", "map");
        let g = t.on_goal(&goal("odom", 1.0, 2.0, 0.5, 1)).unwrap();
        assert_eq!(g.id, 1);
        let (id, p) = t.goal_in_odom().unwrap();
        assert_eq!(id, 1);
        assert!((p.x - 1.0).abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12 && (p.theta - 0.5).abs() < 1e-12);
        // A leading slash (old publishers) names the same frame.
        assert!(t.on_goal(&goal("/odom", 1.0, 2.0, 0.5, 2)).is_ok());
    }

    #[test]
    fn a_map_goal_is_moved_into_odom_with_the_latest_transform() {
        let mut t = GoalTracker::new("odom", "map");
        // A map goal before any transform waits (RViz users click once).
        let g = t.on_goal(&goal("map", 1.0, 0.0, 0.0, 1)).unwrap();
        assert!(t.goal_in_odom().is_none());
        // Odom sits at (1, 1) in the map, turned +90°: map point (1, 2) is 1 m ahead of odom's origin.
        assert!(!t.on_tf(&tf("odom", "base_footprint", 5.0, 5.0, 1.0)), "other edges are ignored");
        assert!(t.on_tf(&tf("map", "odom", 1.0, 1.0, PI / 2.0)));
        assert_eq!(t.goal_in_odom().map(|(id, _)| id), Some(g.id), "the waiting goal is sent once the transform is there");
        t.on_goal(&goal("map", 1.0, 2.0, PI / 2.0, 1)).unwrap();
        let (_, p) = t.goal_in_odom().unwrap();
        assert!((p.x - 1.0).abs() < 1e-12 && p.y.abs() < 1e-12 && p.theta.abs() < 1e-12, "{p:?}");
        // A localisation correction moves the goal with it, same id.
        t.on_tf(&tf("map", "odom", 1.0, 1.5, PI / 2.0));
        let (id, p) = t.goal_in_odom().unwrap();
        assert_eq!(id, 2);
        assert!((p.x - 0.5).abs() < 1e-12 && p.y.abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn another_frame_is_refused_by_name() {
        let mut t = GoalTracker::new("odom", "map");
        let e = t.on_goal(&goal("base_link", 1.0, 0.0, 0.0, 1)).unwrap_err();
        let m = e.to_string();
        assert!(m.contains("\"base_link\"") && m.contains("\"odom\"") && m.contains("\"map\""), "{m}");
        assert!(t.goal_in_odom().is_none());
        let e = t.on_goal(&goal("odom", f64::NAN, 0.0, 0.0, 1)).unwrap_err();
        assert!(matches!(e, GoalError::NonFinite { .. }), "{e}");
    }

    #[test]
    fn a_repeated_message_keeps_its_id_a_new_one_gets_the_next() {
        let mut t = GoalTracker::new("odom", "map");
        assert_eq!(t.on_goal(&goal("odom", 1.0, 0.0, 0.0, 7)).unwrap().id, 1);
        assert_eq!(t.on_goal(&goal("odom", 1.0, 0.0, 0.0, 7)).unwrap().id, 1);
        assert_eq!(t.on_goal(&goal("odom", 1.0, 0.0, 0.0, 8)).unwrap().id, 2, "a new click at the same spot is a new goal");
        assert_eq!(t.on_goal(&goal("odom", 2.0, 0.0, 0.0, 8)).unwrap().id, 3);
    }

    #[test]
    fn compose_and_inverse_agree() {
        let a = Pose2 { x: 0.3, y: -1.2, theta: 2.5 };
        let b = Pose2 { x: -2.0, y: 0.7, theta: -0.4 };
        let r = a.inverse().compose(&a.compose(&b));
        assert!((r.x - b.x).abs() < 1e-12 && (r.y - b.y).abs() < 1e-12 && (r.theta - b.theta).abs() < 1e-12, "{r:?}");
    }
}
