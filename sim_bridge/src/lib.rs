//! sim_bridge: a headless TurtleBot3-burger simulator, the DWA + A* expert, demonstration
//! data collection, and the iceoryx2 bridge that makes it the runtime's peer process.
//!
//! The core (`geometry`, `world`, `robot`, `lidar`, `grid`, `expert`, `sim`) is pure:
//! no IPC, no clock. `server` wires it to iceoryx2; `dataset` writes demonstrations.

pub mod barn_like;
pub mod expert;
pub mod geometry;
pub mod grid;
pub mod lidar;
pub mod robot;
pub mod sim;
pub mod world;
pub mod collect;
/// The dataset format lives in its own crate (the ROS 2 recorder writes it too).
pub use e2enav_dataset as dataset;
pub mod server;
pub mod plot;
