//! The free-space decision for a YUYV sample, looked up by its (Y, U, V) without making RGB:
//! one bit per BT.601 colour (2^24 bits, 2 MiB), each the [`crate::FreeSpaceClassifier`]'s decision on
//! the RGB that `omnicam::pixel::yuv_to_rgb` gives, so the scan is exactly the scan of the
//! converted pixels. Bits are ordered (U, V, Y): the 256 Y of one chroma pair are one row of
//! four words. A row is made the first time a sample of its chroma is looked up (256
//! conversions, about a microsecond), so a new classifier costs its first YUYV frame only the
//! rows that frame touches, not the whole table (tens of milliseconds).

use crate::rgb_decisions::RgbDecisions;
use std::sync::atomic::{AtomicU64, Ordering};

const ROWS: usize = 1 << 16;

/// One bit per (Y, U, V), rows made on first use. Shared between threads: a row is a pure
/// function of the classifier, so two threads making the same row write the same bits.
pub struct YuvTable {
    rgb: RgbDecisions,
    /// Bit (U << 8 | V) says whether that chroma's row is made.
    made: Box<[AtomicU64]>,
    free: Box<[AtomicU64]>,
}

impl std::fmt::Debug for YuvTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let made: u32 = self.made.iter().map(|w| w.load(Ordering::Relaxed).count_ones()).sum();
        write!(f, "YuvTable {{ rows made: {made} of {ROWS} }}")
    }
}

fn zeroed(words: usize) -> Box<[AtomicU64]> {
    (0..words).map(|_| AtomicU64::new(0)).collect()
}

impl YuvTable {
    /// An empty table of a classifier's RGB decisions (rows are made as they are looked up;
    /// [`crate::FreeSpaceClassifier::yuv_table`] makes and shares it).
    pub(crate) fn of(rgb: RgbDecisions) -> Self {
        Self {
            rgb,
            made: zeroed(ROWS / 64),
            free: zeroed(ROWS * 4),
        }
    }

    /// Whether the colour (`y`, `u`, `v`) is free space.
    #[inline(always)]
    pub fn is_free(&self, y: u8, u: u8, v: u8) -> bool {
        let row = (usize::from(u) << 8) | usize::from(v);
        // Acquire: a row seen as made is seen with its bits.
        if (self.made[row >> 6].load(Ordering::Acquire) >> (row & 63)) & 1 == 0 {
            self.make_row(row);
        }
        let word = self.free[(row << 2) | usize::from(y >> 6)].load(Ordering::Relaxed);
        (word >> (y & 63)) & 1 == 1
    }

    #[cold]
    #[inline(never)]
    fn make_row(&self, row: usize) {
        // BT.601 limited range exactly as `yuv_to_rgb`.
        let (d, e) = ((row >> 8) as i32 - 128, (row & 255) as i32 - 128);
        let (red, green, blue) = (409 * e, -100 * d - 208 * e, 516 * d);
        let clamp = |x: i32| ((x + 128) >> 8).clamp(0, 255) as u8;
        for quarter in 0..4 {
            let mut bits = 0u64;
            for k in 0..64 {
                let c = 298 * ((quarter * 64 + k) as i32 - 16);
                let is_free = self.rgb.is_free(clamp(c + red), clamp(c + green), clamp(c + blue));
                bits |= u64::from(is_free) << k;
            }
            self.free[(row << 2) | quarter].store(bits, Ordering::Relaxed);
        }
        self.made[row >> 6].fetch_or(1 << (row & 63), Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use crate::{ColourHistogram, ColourLayout, ColourSpace, FreeSpaceClassifier};
    use omnicam::pixel::yuv_to_rgb;

    /// A classifier with free and non-free cells all over the cube: a histogram of a skewed
    /// pseudo-random colour stream.
    fn classifier(space: ColourSpace) -> FreeSpaceClassifier {
        let layout = ColourLayout {
            space,
            bins_per_channel: 16,
        };
        let mut h = ColourHistogram::with_layout(layout).expect("layout");
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let colours = std::iter::repeat_with(|| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let [r, g, b, ..] = state.to_le_bytes();
            [r, g, b]
        });
        h.add_pixels(colours.take(400_000).filter(|[r, g, b]| r > g && (r ^ b) & 64 == 0));
        h.classifier(0.0001).expect("classifier")
    }

    #[test]
    fn every_yuv_colour_gets_the_decision_of_its_rgb_with_rows_made_by_two_threads() {
        for space in [ColourSpace::Rgb, ColourSpace::Hsv] {
            let classifier = classifier(space);
            let table = classifier.yuv_table();
            // Two threads share the table, each making the rows of the U values it meets
            // first (even U ascending, odd U descending), then checking all 2^24 colours.
            let counts: Vec<(u64, u64)> = std::thread::scope(|s| {
                let order = |first: bool| -> Vec<u8> {
                    let (even, odd): (Vec<u8>, Vec<u8>) = (0..=255u8).partition(|u| u % 2 == 0);
                    if first {
                        even.into_iter().chain(odd).collect()
                    } else {
                        odd.into_iter().rev().chain(even.into_iter().rev()).collect()
                    }
                };
                let workers: Vec<_> = [true, false]
                    .map(|first| {
                        let us = order(first);
                        let classifier = &classifier;
                        s.spawn(move || {
                            let (mut free, mut mismatched) = (0u64, 0u64);
                            for u in us {
                                for v in 0..=255u8 {
                                    for y in 0..=255u8 {
                                        let (r, g, b) = yuv_to_rgb(y, u, v);
                                        let expected = classifier.is_free(r, g, b);
                                        free += u64::from(expected);
                                        mismatched += u64::from(table.is_free(y, u, v) != expected);
                                    }
                                }
                            }
                            (free, mismatched)
                        })
                    })
                    .into();
                workers.into_iter().map(|w| w.join().expect("worker")).collect()
            });
            for (free, mismatched) in counts {
                assert_eq!(mismatched, 0, "{space:?}");
                // Both decisions occur often: the comparison means something.
                assert!(
                    free > 1 << 20 && free < (1 << 24) - (1 << 20),
                    "{space:?}: {free} free colours"
                );
            }
            // A clone shares the table; a new classifier starts with none made.
            assert!(std::ptr::eq(classifier.clone().yuv_table(), table));
            assert!(format!("{:?}", classifier.without_yuv_table().yuv_table()).contains("rows made: 0 of"));
        }
    }
}
