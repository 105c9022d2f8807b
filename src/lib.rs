//! e2enav: a real-time runtime for learned end-to-end lidar navigation policies.
//!
//! [`wire`] is the contract shared with every peer process (always built). The runtime
//! itself is behind the `runtime` feature (on by default):
//! - pure core, no IPC and no clock: [`preprocess`], [`window`], [`policy`], [`guards`],
//!   [`control`] (one tick), [`clock`] (the time trait and the drift-free ticker);
//! - plumbing: [`model`] (metadata + tract plans), [`runtime`] (the iceoryx2 loop),
//!   [`telemetry`] (writer thread and histograms), [`config`].

pub mod alloc_probe;
pub mod realtime;
pub mod reports;
pub mod wire;
pub mod world_roles;

#[cfg(feature = "runtime")]
pub mod clock;
#[cfg(feature = "runtime")]
pub mod config;
#[cfg(feature = "runtime")]
pub mod eval;
#[cfg(feature = "runtime")]
pub mod control;
#[cfg(feature = "runtime")]
pub mod guards;
#[cfg(feature = "runtime")]
pub mod model;
#[cfg(feature = "runtime")]
pub mod policy;
#[cfg(feature = "runtime")]
pub mod preprocess;
#[cfg(feature = "runtime")]
pub mod record;
#[cfg(feature = "runtime")]
pub mod runtime;
#[cfg(feature = "runtime")]
pub mod soak;
#[cfg(feature = "runtime")]
pub mod telemetry;
#[cfg(feature = "runtime")]
pub mod window;
