//! `imps replay FILE.mcap`: a recorded run (an MCAP log of `imps run` or `imps serve`,
//! `docs/logs.md`) read back ([`recording`]) and republished on the Zenoh key space of
//! `imps serve` ([`zenoh`], `docs/zenoh.md`).

pub mod recording;
#[cfg(feature = "serve")]
pub mod zenoh;

pub use recording::{Recording, RecordingError};
