//! The adapters between the pure core and the outside world: models from disk into tract
//! ([`model`]), the runtime config ([`config`]), the iceoryx2 loop ports ([`ipc`]), telemetry
//! ([`telemetry`]), the route layer's planner thread ([`planner`]), MCAP recording and replay ([`record`]), real-time setup and the OS clock
//! ([`realtime`]), and the allocation probe the zero-allocation test reads ([`alloc_probe`]).

pub mod alloc_probe;
pub mod config;
pub mod ipc;
pub mod model;
#[cfg(feature = "onnxruntime")]
pub mod ort_backend;
pub mod planner;
pub mod realtime;
pub mod record;
pub mod telemetry;
