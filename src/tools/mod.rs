//! The harness around the runtime, out of the robot's hot code: the config and model check
//! ([`check`], always built: a robot needs it too), and behind the `tools` feature the
//! closed-loop evaluation ([`eval`], its tables by world difficulty in [`eval_report`]), the
//! real-time soak and its load generator ([`soak`], [`stress`]), and how they start, find and
//! stop the other processes ([`process`]).

pub mod check;
#[cfg(feature = "tools")]
pub mod eval;
#[cfg(feature = "tools")]
pub mod eval_report;
#[cfg(feature = "tools")]
pub mod process;
#[cfg(feature = "tools")]
pub mod soak;
#[cfg(feature = "tools")]
pub mod stress;
