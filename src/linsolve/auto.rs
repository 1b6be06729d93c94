//! [`super::Preconditioner::Auto`]: Jacobi or Jacobi with deflation, chosen from the
//! iterations of the last Jacobi solve.
//!
//! Deflation ([`super::Deflation`]) costs about twelve SpMVs of setup per solve and a third
//! of one per iteration, and needs 10-17 iterations on the 2D PPE; so it pays when Jacobi
//! needs more than about [`SWITCH_AT`] iterations (docs/performance.md, "Subdomain
//! deflation of the PPE"). [`AutoChoice`] starts with Jacobi, switches to deflation after
//! a Jacobi solve above [`SWITCH_AT`] iterations, and while deflating solves once with
//! Jacobi every [`PROBE_EVERY`] solves to see whether it still needs to. The choice
//! depends on the solves so far, so it is part of a simulation's saved state
//! (`src/mps/state.rs`): a resumed run makes the same choices.

use super::Preconditioner;

/// Jacobi iterations above which the next solves are deflated.
pub const SWITCH_AT: usize = 35;

/// While deflating, every this many solves one is Jacobi's (the probe).
pub const PROBE_EVERY: u32 = 100;

/// The state of the choice.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AutoChoice {
    /// The last Jacobi solve needed more than [`SWITCH_AT`] iterations.
    pub deflate: bool,
    /// Deflated solves since the last Jacobi one.
    pub since_probe: u32,
}

impl AutoChoice {
    /// The preconditioner of the next solve.
    pub fn pick(&self) -> Preconditioner {
        if self.deflate && self.since_probe < PROBE_EVERY {
            Preconditioner::Deflated
        } else {
            Preconditioner::Jacobi
        }
    }

    /// Records a solve with `used` ([`AutoChoice::pick`]'s choice) that took `iterations`.
    pub fn record(&mut self, used: Preconditioner, iterations: usize) {
        match used {
            Preconditioner::Deflated => self.since_probe = self.since_probe.saturating_add(1),
            _ => {
                self.deflate = iterations > SWITCH_AT;
                self.since_probe = 0;
            }
        }
    }
}
