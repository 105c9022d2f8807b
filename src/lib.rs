//! e2enav: a real-time runtime for learned end-to-end lidar navigation policies.
//!
//! [`wire`] is the contract shared with every peer process (always built). The runtime
//! itself (policies on tract, guards, the fixed-rate loop) is behind the `runtime` feature.

pub mod wire;
