//! Restartable state on disk (issue 13): `imps run --checkpoint-every N` writes the case
//! and the simulation's state ([`crate::mps::SimState`]) every `N` steps, through a
//! `.partial` file renamed when whole, so a crash while writing leaves the previous
//! checkpoint intact; `imps resume CHECKPOINT` rebuilds the run from it and continues it
//! bit for bit as the uninterrupted run (`tests/resume.rs`).
//!
//! Not in a checkpoint: queued controller changes (a checkpoint is taken at a step
//! boundary, after they were applied), the sinks' own state (a time average over a window
//! that began before the checkpoint restarts at the resume) and the wall driver's counters.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The file format's version.
pub const FORMAT: u32 = 1;

/// The bytes a checkpoint file begins with (then the postcard encoding of [`Checkpoint`]).
const MAGIC: &[u8; 8] = b"imps-ckp";

/// What a checkpoint file holds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Checkpoint {
    pub format: u32,
    /// The case's file name (for messages) and name.
    pub origin: String,
    pub name: String,
    /// The case text after its `--set` overrides (`Scene::text`).
    pub case_text: String,
    /// The step count the run was asked for, from its start: `imps resume` runs to it.
    pub total_steps: usize,
    /// [`crate::mps::SimState::to_bytes`].
    pub state: Vec<u8>,
}

impl Checkpoint {
    /// Write atomically: a `.partial` file next to `path`, renamed onto it when whole.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let mut bytes = MAGIC.to_vec();
        bytes.extend(postcard::to_allocvec(self).map_err(std::io::Error::other)?);
        write_atomically(path, &bytes)
    }

    /// Read a checkpoint, with an error that names the file and what is wrong.
    pub fn read(path: &Path) -> Result<Self, String> {
        let bytes =
            std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        let body = bytes
            .strip_prefix(MAGIC.as_slice())
            .ok_or_else(|| format!("{} is not an imps checkpoint", path.display()))?;
        let c: Checkpoint = postcard::from_bytes(body)
            .map_err(|e| format!("{} is not a whole imps checkpoint: {e}", path.display()))?;
        if c.format != FORMAT {
            return Err(format!(
                "{} is a checkpoint of format {} (this build reads {FORMAT})",
                path.display(),
                c.format
            ));
        }
        Ok(c)
    }
}

/// Write `bytes` to a `.partial` file next to `path` and rename it onto `path` when whole,
/// so `path` is never half written.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(tmp, path)
}

/// A run's checkpoint plan: every `every` steps to `path`.
#[derive(Clone, Debug)]
pub struct Checkpointing {
    pub every: usize,
    pub path: PathBuf,
    pub origin: String,
    pub name: String,
    pub case_text: String,
    pub total_steps: usize,
}
