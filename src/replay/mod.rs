//! `imps replay FILE.mcap`: a recorded run (an MCAP log of `imps run` or `imps serve`,
//! `docs/logs.md`) read back ([`recording`]), republished on the Zenoh key space of
//! `imps serve` ([`zenoh`], `docs/zenoh.md`), or fed to another sink ([`feed`]: the
//! conversion to a Rerun recording).

pub mod feed;
pub mod recording;
#[cfg(feature = "serve")]
pub mod zenoh;

pub use recording::{Recording, RecordingError};
