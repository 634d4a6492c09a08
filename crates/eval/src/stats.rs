//! Statistics of range differences (paper Tables 2-4).

use serde::Serialize;

/// Summary of `reference - omnicam` differences for one range model against one reference.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DifferenceStats {
    /// Pairs compared.
    pub measurements: usize,
    /// Mean |difference|, metres (all pairs).
    pub mean_abs_m: f64,
    /// Mean |difference| / reference, percent (all pairs).
    pub mean_abs_pct: f64,
    /// Median |difference|, metres.
    pub median_abs_m: f64,
    /// Mean difference (bias), metres; positive = the omnicam measures short.
    pub mean_m: f64,
    /// Differences <= -1 m (Table 2).
    pub le_minus_1m: usize,
    /// Differences >= 1 m (Table 2).
    pub ge_1m: usize,
    /// Percentage of all differences with |d| >= 2.5 m (Table 2's last column, see the report).
    pub abs_ge_2_5m_pct: f64,
    /// Skewness of the differences (Table 3).
    pub skewness_differences: f64,
    /// Skewness of the reference ranges (Table 3).
    pub skewness_reference: f64,
    /// The paper-style trimmed set: pairs with |d| < 1 m (figure 9 discards the rest).
    pub trimmed_measurements: usize,
    /// Mean |difference| over the trimmed set, metres.
    pub trimmed_mean_abs_m: f64,
    /// Mean percentage |difference| over the trimmed set.
    pub trimmed_mean_abs_pct: f64,
}

/// Sample skewness (Fisher-Pearson, biased), 0 for fewer than 3 values or no spread.
pub fn skewness(values: &[f64]) -> f64 {
    let n = values.len() as f64;
    if values.len() < 3 {
        return 0.0;
    }
    let mean = values.iter().sum::<f64>() / n;
    let m2 = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let m3 = values.iter().map(|v| (v - mean).powi(3)).sum::<f64>() / n;
    if m2 <= 0.0 { 0.0 } else { m3 / m2.powf(1.5) }
}

/// Statistics of pairs `(reference_m, omnicam_m)`.
pub fn difference_stats(pairs: &[(f64, f64)]) -> DifferenceStats {
    if pairs.is_empty() {
        return DifferenceStats::default();
    }
    let diffs: Vec<f64> = pairs.iter().map(|(r, o)| r - o).collect();
    let refs: Vec<f64> = pairs.iter().map(|(r, _)| *r).collect();
    let n = diffs.len() as f64;
    let mut abs: Vec<f64> = diffs.iter().map(|d| d.abs()).collect();
    let pct: Vec<f64> = pairs.iter().map(|(r, o)| 100.0 * (r - o).abs() / r.max(1e-9)).collect();
    let trimmed: Vec<usize> = (0..diffs.len()).filter(|&i| abs[i] < 1.0).collect();
    let tn = trimmed.len().max(1) as f64;
    let stats = DifferenceStats {
        measurements: diffs.len(),
        mean_abs_m: abs.iter().sum::<f64>() / n,
        mean_abs_pct: pct.iter().sum::<f64>() / n,
        median_abs_m: 0.0,
        mean_m: diffs.iter().sum::<f64>() / n,
        le_minus_1m: diffs.iter().filter(|&&d| d <= -1.0).count(),
        ge_1m: diffs.iter().filter(|&&d| d >= 1.0).count(),
        abs_ge_2_5m_pct: 100.0 * abs.iter().filter(|&&a| a >= 2.5).count() as f64 / n,
        skewness_differences: skewness(&diffs),
        skewness_reference: skewness(&refs),
        trimmed_measurements: trimmed.len(),
        trimmed_mean_abs_m: trimmed.iter().map(|&i| abs[i]).sum::<f64>() / tn,
        trimmed_mean_abs_pct: trimmed.iter().map(|&i| pct[i]).sum::<f64>() / tn,
    };
    abs.sort_by(f64::total_cmp);
    DifferenceStats {
        median_abs_m: abs[abs.len() / 2],
        ..stats
    }
}

/// Precision and recall of the free-space classification of pixels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Classification {
    /// Pixels classified free that are floor.
    pub true_free: u64,
    /// Pixels classified free that are not floor.
    pub false_free: u64,
    /// Floor pixels classified non-free.
    pub missed_free: u64,
    /// Non-floor pixels classified non-free.
    pub true_obstacle: u64,
}

impl Classification {
    /// TP / (TP + FP) for the class "free".
    pub fn precision(&self) -> f64 {
        self.true_free as f64 / (self.true_free + self.false_free).max(1) as f64
    }
    /// TP / (TP + FN) for the class "free".
    pub fn recall(&self) -> f64 {
        self.true_free as f64 / (self.true_free + self.missed_free).max(1) as f64
    }
    /// Share of obstacle pixels correctly classified non-free.
    pub fn obstacle_recall(&self) -> f64 {
        self.true_obstacle as f64 / (self.true_obstacle + self.false_free).max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        assert!((skewness(&[1.0, 2.0, 3.0]) - 0.0).abs() < 1e-12);
        assert!(skewness(&[0.0, 0.0, 0.0, 10.0]) > 1.0);
        let s = difference_stats(&[(2.0, 1.9), (3.0, 3.2), (1.0, 3.0), (4.0, 1.0)]);
        assert_eq!(s.measurements, 4);
        assert_eq!((s.le_minus_1m, s.ge_1m), (1, 1));
        assert!((s.abs_ge_2_5m_pct - 25.0).abs() < 1e-9);
        assert_eq!(s.trimmed_measurements, 2);
        assert!((s.trimmed_mean_abs_m - 0.15).abs() < 1e-9);
        assert!((s.mean_abs_m - (0.1 + 0.2 + 2.0 + 3.0) / 4.0).abs() < 1e-9);
    }
}
