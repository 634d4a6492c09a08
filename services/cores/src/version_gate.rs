//! Which model versions a ranger takes (issue 29). A histogram or a calibration at version
//! `u64::MAX` used to pin every ranger for good: nothing newer could ever come. Now a version
//! is taken only within [`MAX_VERSION`] and at most [`MAX_VERSION_STEP`] past the one in use;
//! an increment must be newer than the model it changes; and a ranger whose version was pushed
//! past the trainer's (a forged message, or a trainer that restarted without its state) follows
//! the trainer again once [`REANCHOR_SNAPSHOTS`] full snapshots in a row, each newer than the
//! last, come below its own version.

/// No model version is larger: 2⁴⁸ (a trainer publishing 100 versions a second takes 89 000
/// years to get there).
pub const MAX_VERSION: u64 = 1 << 48;

/// Farthest a version may be ahead of the one in use: 2²⁰ (29 hours of a trainer's increments
/// at 10 frames/s missed).
pub const MAX_VERSION_STEP: u64 = 1 << 20;

/// Full snapshots in a row below the version in use, each newer than the one before, that
/// re-anchor the ranger on them.
pub const REANCHOR_SNAPSHOTS: u32 = 3;

/// What to do with a version.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VersionVerdict {
    /// Newer than the one in use, within the bounds: take it.
    Take,
    /// Below the one in use: take it, the ranger follows a trainer that went back.
    Reanchor,
    /// Older than or equal to the one in use: ignore it (a repeat, a late reply).
    Stale,
}

/// Why a version is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VersionError {
    /// Beyond [`MAX_VERSION`].
    #[error("version {0} is beyond the largest plausible version 2^48")]
    TooLarge(u64),
    /// Too far ahead of the version in use.
    #[error("version {version} is {step} past the version in use {current} (at most 2^20)")]
    Jump {
        /// The version received.
        version: u64,
        /// The one in use.
        current: u64,
        /// How far ahead.
        step: u64,
    },
}

/// The run of older snapshots that may re-anchor the version.
#[derive(Debug, Clone, Default)]
pub struct VersionGate {
    run: Option<(u64, u32)>,
}

impl VersionGate {
    /// Judges a version against the one in use (`None`: nothing in use yet). `snapshot`: a full
    /// model (may re-anchor) rather than an increment.
    pub fn judge(
        &mut self,
        current: Option<u64>,
        version: u64,
        snapshot: bool,
    ) -> Result<VersionVerdict, VersionError> {
        if version > MAX_VERSION {
            return Err(VersionError::TooLarge(version));
        }
        let Some(current) = current else {
            self.run = None;
            return Ok(VersionVerdict::Take);
        };
        if version > current {
            let step = version - current;
            if step > MAX_VERSION_STEP {
                return Err(VersionError::Jump { version, current, step });
            }
            self.run = None;
            return Ok(VersionVerdict::Take);
        }
        if !snapshot || version == current {
            return Ok(VersionVerdict::Stale);
        }
        let count = match self.run {
            Some((last, count)) if version > last => count + 1,
            _ => 1,
        };
        if count >= REANCHOR_SNAPSHOTS {
            self.run = None;
            return Ok(VersionVerdict::Reanchor);
        }
        self.run = Some((version, count));
        Ok(VersionVerdict::Stale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use VersionVerdict::{Reanchor, Stale, Take};

    #[test]
    fn versions_far_off_are_refused_and_a_pushed_ranger_follows_the_trainer_again() {
        let mut g = VersionGate::default();
        assert_eq!(g.judge(None, 5, true), Ok(Take));
        assert!(matches!(g.judge(None, u64::MAX, true), Err(VersionError::TooLarge(_))));
        assert!(matches!(
            g.judge(Some(5), 5 + (1 << 21), false),
            Err(VersionError::Jump { .. })
        ));
        assert_eq!(g.judge(Some(5), 6, false), Ok(Take));
        assert_eq!(g.judge(Some(6), 6, false), Ok(Stale), "a repeated increment");
        assert_eq!(g.judge(Some(6), 4, false), Ok(Stale), "a late increment");
        // Pushed to 1000 by a forged snapshot: the trainer's own snapshots 10, 20, 30 re-anchor.
        assert_eq!(g.judge(Some(1000), 10, true), Ok(Stale));
        assert_eq!(g.judge(Some(1000), 20, true), Ok(Stale));
        assert_eq!(g.judge(Some(1000), 30, true), Ok(Reanchor));
        // Repeats of one old snapshot never do.
        for _ in 0..5 {
            assert_eq!(g.judge(Some(1000), 10, true), Ok(Stale));
        }
    }
}
