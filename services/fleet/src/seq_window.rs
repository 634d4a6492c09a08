//! Which frame sequence numbers a consumer takes (issue 29): the expected one or a few ahead of
//! it (a driver that ran ahead), never "anything larger". One frame far off (a glitch, a forged
//! `seq = u64::MAX`) is ignored and moves nothing; a driver whose counter really restarted or
//! jumped is followed once [`RESYNC_FRAMES`] frames in a row count on from the new place.

/// Frames ahead of the expected one that are still taken as the robot's next (the ones between
/// are counted dropped): 65 536, nearly two hours at 10 frames/s.
pub const SEQ_WINDOW: u64 = 1 << 16;

/// Consecutive frames (each the previous + 1) outside the window that re-anchor the sequence.
pub const RESYNC_FRAMES: u32 = 3;

/// What to do with a frame of a given sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// Use it; `dropped` frames between the expected one and it never came.
    Take {
        /// Frames skipped.
        dropped: u64,
        /// The sequence was re-anchored here (a driver restart or a counter jump).
        resynced: bool,
    },
    /// Behind the expected frame: a repeat, ignored.
    Duplicate,
    /// Far ahead of the window: ignored until frames after it confirm the jump.
    OutOfWindow,
}

/// The expected sequence number and the run of frames that may re-anchor it.
#[derive(Debug, Clone, Default)]
pub struct SeqWindow {
    next: Option<u64>,
    /// The last frame outside the window and how many came in a row counting on to it.
    run: Option<(u64, u32)>,
}

impl SeqWindow {
    /// The next sequence number wanted (0 before any frame).
    pub fn next_seq(&self) -> u64 {
        self.next.unwrap_or(0)
    }

    fn in_window(&self, seq: u64) -> Option<u64> {
        let next = self.next?;
        (seq >= next && seq - next < SEQ_WINDOW).then(|| seq - next)
    }

    /// Judges a frame whose header was accepted.
    pub fn judge(&mut self, seq: u64) -> SeqVerdict {
        let resynced = match (self.next, self.in_window(seq)) {
            (None, _) => false,
            (Some(_), Some(dropped)) => {
                self.take(seq);
                return SeqVerdict::Take {
                    dropped,
                    resynced: false,
                };
            }
            (Some(next), None) => {
                let count = match self.run {
                    Some((last, count)) if last.checked_add(1) == Some(seq) => count + 1,
                    _ => 1,
                };
                self.run = Some((seq, count));
                if count < RESYNC_FRAMES {
                    return if seq < next {
                        SeqVerdict::Duplicate
                    } else {
                        SeqVerdict::OutOfWindow
                    };
                }
                true
            }
        };
        self.take(seq);
        SeqVerdict::Take { dropped: 0, resynced }
    }

    fn take(&mut self, seq: u64) {
        self.next = Some(seq.saturating_add(1));
        self.run = None;
    }

    /// A frame whose header was rejected: acknowledged past it (a lock-step simulator must not
    /// stall on it) only if it lies in the window; a far-off one moves nothing.
    pub fn skip_rejected(&mut self, seq: u64) {
        if self.in_window(seq).is_some() {
            self.next = Some(seq.saturating_add(1));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn take(dropped: u64) -> SeqVerdict {
        SeqVerdict::Take {
            dropped,
            resynced: false,
        }
    }

    #[test]
    fn one_far_frame_moves_nothing_and_the_next_frames_are_taken() {
        let mut w = SeqWindow::default();
        assert_eq!(w.judge(0), take(0));
        assert_eq!(w.judge(1), take(0));
        assert_eq!(w.judge(u64::MAX), SeqVerdict::OutOfWindow);
        assert_eq!(w.next_seq(), 2, "the forged frame did not move the expected one");
        assert_eq!(w.judge(2), take(0));
        assert_eq!(w.judge(5), take(2), "a driver that ran ahead: 3 and 4 dropped");
        assert_eq!(w.judge(5), SeqVerdict::Duplicate);
        w.skip_rejected(u64::MAX);
        assert_eq!(w.next_seq(), 6, "a rejected far-off frame moves nothing");
        w.skip_rejected(6);
        assert_eq!(w.next_seq(), 7, "a rejected frame in the window is acknowledged past");
    }

    #[test]
    fn a_driver_that_restarts_from_zero_is_followed_after_three_frames_in_a_row() {
        let mut w = SeqWindow::default();
        for seq in 0..100 {
            assert_eq!(w.judge(seq), take(0));
        }
        assert_eq!(w.judge(0), SeqVerdict::Duplicate);
        assert_eq!(w.judge(1), SeqVerdict::Duplicate);
        assert_eq!(
            w.judge(2),
            SeqVerdict::Take {
                dropped: 0,
                resynced: true
            }
        );
        assert_eq!(w.judge(3), take(0));
        // Repeats of one old frame never re-anchor: they do not count on.
        for _ in 0..10 {
            assert_eq!(w.judge(1), SeqVerdict::Duplicate);
        }
        assert_eq!(w.next_seq(), 4);
    }

    #[test]
    fn a_first_frame_at_the_end_of_the_range_is_left_behind_by_real_ones() {
        let mut w = SeqWindow::default();
        assert_eq!(w.judge(u64::MAX), take(0));
        assert_eq!(w.judge(7), SeqVerdict::Duplicate);
        assert_eq!(w.judge(8), SeqVerdict::Duplicate);
        assert!(matches!(w.judge(9), SeqVerdict::Take { resynced: true, .. }));
        assert_eq!(w.judge(10), take(0));
    }
}
