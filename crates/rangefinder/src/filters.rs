//! The false-positive and false-negative filters of §3.2.1 (figure 3) on one scanline.

/// Index of the hit point on a scanline whose pixel `i` is free space iff `is_free(i)`, scanning
/// outward from index 0 over `len` pixels.
///
/// - **False-positive filter** (figure 3a): a non-free pixel is the hit point only if the
///   `nonfree_run` pixels behind it are non-free too.
/// - **False-negative filter** (figure 3b): inside that sequence a run of fewer than
///   `grouped_free` free pixels is negated (counted as non-free); a run of `grouped_free` or
///   more free pixels rejects the candidate, and the search resumes after the run.
///
/// A candidate whose sequence is cut off by the end of the scanline is not a hit (not enough
/// evidence): the beam reports maximum range.
#[inline(always)]
pub fn first_hit(
    len: usize,
    nonfree_run: usize,
    grouped_free: usize,
    is_free: impl Fn(usize) -> bool,
) -> Option<usize> {
    let mut i = 0;
    while i < len {
        if is_free(i) {
            i += 1;
            continue;
        }
        let candidate = i;
        let mut behind = 0; // non-free (or negated free) pixels behind the candidate
        let mut j = candidate + 1;
        let mut rejected_at = None;
        while behind < nonfree_run {
            if j >= len {
                return None;
            }
            if !is_free(j) {
                behind += 1;
                j += 1;
                continue;
            }
            // A run of free pixels: how long is it (up to `grouped_free`)?
            let mut run = 0;
            while j + run < len && run < grouped_free && is_free(j + run) {
                run += 1;
            }
            if run >= grouped_free.max(1) {
                rejected_at = Some(j + run);
                break;
            }
            if j + run >= len {
                return None;
            }
            behind += run; // negated: the short free run counts as non-free
            j += run;
        }
        match rejected_at {
            None => return Some(candidate),
            Some(next) => i = next,
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::first_hit;

    /// 'o' free, 'x' non-free.
    fn hit(line: &str, n: usize, k: usize) -> Option<usize> {
        let free: Vec<bool> = line.chars().map(|c| c == 'o').collect();
        first_hit(free.len(), n, k, |i| free[i])
    }

    #[test]
    fn figure_3a_a_hit_needs_n_non_free_pixels_behind_it() {
        // N = 4: the 'x' at index 3 has four non-free pixels behind it.
        assert_eq!(hit("oooxxxxxoo", 4, 2), Some(3));
        // Only three behind: a false positive, no hit.
        assert_eq!(hit("oooxxxoooooo", 4, 2), None);
        // A lone false positive before the real boundary.
        assert_eq!(hit("ooxoooooxxxxxx", 4, 2), Some(8));
    }

    #[test]
    fn figure_3b_short_free_runs_are_negated_long_ones_reject() {
        // K = 2: one free pixel inside the sequence is negated; the hit stands.
        assert_eq!(hit("ooxoxxxoo", 4, 2), Some(2));
        // Two free pixels: the candidate is rejected; more free space starts there.
        assert_eq!(hit("ooxooxxxxx", 4, 2), Some(5));
        assert_eq!(hit("ooxxooooo", 4, 2), None);
    }

    #[test]
    fn edge_cases() {
        // Hit at the first pixel.
        assert_eq!(hit("xxxxxooo", 4, 2), Some(0));
        // A candidate within N of the end of the scanline: not enough evidence.
        assert_eq!(hit("oooooxxx", 4, 2), None);
        assert_eq!(hit("ooooxxxxx", 4, 2), Some(4));
        // All free, all non-free.
        assert_eq!(hit("oooooooo", 4, 2), None);
        assert_eq!(hit("xxxxxxxx", 4, 2), Some(0));
        // Alternating: every free run has length 1 < K, so all are negated.
        assert_eq!(hit("oxoxoxoxox", 4, 2), Some(1));
        // Alternating with K = 1: every free pixel rejects.
        assert_eq!(hit("oxoxoxoxox", 4, 1), None);
        assert_eq!(hit("", 4, 2), None);
    }
}
