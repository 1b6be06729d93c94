//! `imps serve`: the solver as a long-lived stepping process on a Zenoh session, a
//! co-simulation unit. It publishes the particle field (`foxglove.PointCloud`) and small
//! JSON stats, takes wall parameters from controllers, and in lock-step mode advances only
//! when asked. The key space is documented in `docs/zenoh.md`.
//!
//! - [`keys`]: the key space under `imps/<NAME>/`;
//! - [`session`]: the Zenoh configuration (explicit endpoints, no multicast scouting);
//! - [`latency`]: the put-to-frame latency of wall parameters, as the server sees it;
//! - [`sink`]: frames through the [`Sink`](crate::io::Sink) interface;
//! - [`stepper`]: the stepping loop, which owns the simulation and its wall driver;
//!   network callbacks only enqueue [`stepper::Command`]s that the loop handles at step
//!   boundaries.

pub mod keys;
pub mod latency;
pub mod session;
pub mod sink;
pub mod stepper;

pub use keys::KeySpace;
pub use session::SessionOptions;
pub use stepper::{serve, Ready, ServeError, ServeOptions, ServeSummary};
