//! e2enav-ros2: a ROS 2 bridge for the e2enav runtime in pure Rust (ros2-client on RustDDS, no
//! ROS installation). Robot mode: a ROS 2 robot's `/scan`, `/odom`, `/goal_pose` and `/tf` in,
//! `/cmd_vel` and `/diagnostics` out, translated at the edge onto the runtime's iceoryx2
//! services (`e2enav_msgs::wire`), so the runtime runs unchanged. Sim mode: the mirror, the
//! simulator's iceoryx2 services out on ROS 2 and `/cmd_vel` back. Record mode: demonstrations
//! from live ROS 2 streams into the dataset format training reads.
//!
//! - [`msg`]: the ROS 2 messages as serde structs (CDR by RustDDS);
//! - [`scan`]: any lidar's LaserScan → the model's 360 × 1° scan (pure);
//! - [`goal`]: goals in odom or map → odom, map → odom from TF (pure);
//! - [`config`]: the TOML configuration, parsed then validated;
//! - [`bridge`]: the running bridge in robot mode (DDS + iceoryx2);
//! - [`sim_mode`]: the running bridge in sim mode;
//! - [`record`]: demonstrations cut from live streams, one frame per scan (pure);
//! - [`record_mode`]: `record-demo`, the recorder on DDS.

pub mod bridge;
pub mod config;
pub mod goal;
pub mod msg;
pub mod record;
pub mod record_mode;
pub mod scan;
pub mod sim_mode;
