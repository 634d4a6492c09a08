//! The accuracy report in Markdown, with the paper's own numbers side by side.

use crate::AccuracyReport;
use crate::stats::DifferenceStats;
use std::fmt::Write as _;

/// The paper's published figures for one world (Tables 1-4).
#[derive(Debug, Clone, Copy)]
pub struct PaperFigures {
    /// Table 1 probability threshold.
    pub theta: f64,
    /// Table 2.
    pub le_minus_1m: usize,
    /// Table 2.
    pub ge_1m: usize,
    /// Table 2, "No. of Differences >= 2.5m", percent.
    pub ge_2_5m_pct: f64,
    /// Table 3.
    pub skewness_differences: f64,
    /// Table 3 ("skewness of the laser measured data").
    pub skewness_laser: f64,
    /// Table 4.
    pub measurements: usize,
    /// Table 4, metres.
    pub mean_abs_m: f64,
    /// Table 4, percent.
    pub mean_abs_pct: f64,
}

/// The paper's numbers for its two worlds, by world name.
pub fn paper_figures(world: &str) -> Option<PaperFigures> {
    match world {
        "grassmaze" => Some(PaperFigures {
            theta: 0.05,
            le_minus_1m: 443,
            ge_1m: 131,
            ge_2_5m_pct: 21.0,
            skewness_differences: 2.3750,
            skewness_laser: 1.0925,
            measurements: 31324,
            mean_abs_m: 0.1375,
            mean_abs_pct: 7.639,
        }),
        "factory" => Some(PaperFigures {
            theta: 0.075,
            le_minus_1m: 3,
            ge_1m: 1,
            ge_2_5m_pct: 0.0,
            skewness_differences: -0.3747,
            skewness_laser: 0.6555,
            measurements: 9334,
            mean_abs_m: 0.0809,
            mean_abs_pct: 4.493,
        }),
        _ => None,
    }
}

fn paper<T: std::fmt::Display>(p: Option<PaperFigures>, f: impl Fn(PaperFigures) -> T) -> String {
    p.map_or_else(|| "–".to_owned(), |p| f(p).to_string())
}

fn stats_rows(out: &mut String, name: &str, s: &DifferenceStats) {
    let _ = writeln!(
        out,
        "| {name} | {} | {:.4} m | {:.3} % | {:.4} m | {:+.4} m | {} | {:.4} m | {:.3} % |",
        s.measurements,
        s.mean_abs_m,
        s.mean_abs_pct,
        s.median_abs_m,
        s.mean_m,
        s.trimmed_measurements,
        s.trimmed_mean_abs_m,
        s.trimmed_mean_abs_pct
    );
}

/// The Markdown report.
pub fn markdown(r: &AccuracyReport) -> String {
    let mut out = String::new();
    write_intro(&mut out, r);
    write_table1(&mut out, r);
    write_calibration(&mut out, r);
    write_auto_choice(&mut out, r);
    write_tables_2_to_4(&mut out, r);
    write_all_statistics(&mut out, r);
    write_classification(&mut out, r);
    write_figure_list(&mut out);
    out
}

/// Title and what was trained, calibrated and evaluated.
fn write_intro(out: &mut String, r: &AccuracyReport) {
    let c = &r.params;
    let _ = writeln!(
        out,
        "# Accuracy experiment (§4.2): {} — robot `{}`, seed {}\n",
        r.world, r.robot, r.seed
    );
    let _ = writeln!(
        out,
        "{} frames; the first {} train the histogram ({} training pixels, {} of {} bins free at θ) and \
         calibrate the range model ({} samples); the other {} are evaluated. Differences are \
         laser − omnicam on the laser's 180° (each laser beam against the nearest scanline). Only \
         beams the omnicam reports as hits count as measurements; against the laser, only laser \
         returns short of its maximum range.\n",
        r.frames,
        r.training_frames,
        r.training_pixels,
        r.free_bins,
        c.bins_per_channel.pow(3),
        r.calibration_samples,
        r.frames - r.training_frames
    );
}

/// Table 1: the parameters, ours and the paper's.
fn write_table1(out: &mut String, r: &AccuracyReport) {
    let p = paper_figures(&r.world);
    let c = &r.params;
    let _ = writeln!(out, "## Table 1 — parameters\n");
    let _ = writeln!(
        out,
        "| | ScanLines | Nonfreepixels | Groupedpixels | Probabilitythreshold | Rejectiondistance | bins/channel | max range | min range | training margin |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|");
    let _ = writeln!(
        out,
        "| here | {} | {} | {} | {} | {} m | {} | {} m | {} m | {} m |",
        c.scanlines,
        c.nonfree_pixels,
        c.grouped_pixels,
        c.theta(),
        c.rejection_distance_m,
        c.bins_per_channel,
        c.max_range_m,
        c.min_range_m,
        c.training_margin_m
    );
    let _ = writeln!(
        out,
        "| paper | 360 | 20 | 2 | {} | 1.25 m | – | 3.8 m | – | – |\n",
        paper(p, |p| p.theta)
    );
}

/// The eq. 6 fit and the lookup table.
fn write_calibration(out: &mut String, r: &AccuracyReport) {
    let _ = writeln!(out, "## Calibration\n");
    let _ = writeln!(
        out,
        "Eq. 6 fit: α = {:.2} px/rad, RMS {:.4} m over {} of {} samples (outliers trimmed). Lookup table: {} knots.\n",
        r.alpha_fit.alpha_px_per_rad, r.alpha_fit.rms_m, r.alpha_fit.inliers, r.alpha_fit.samples, r.lookup_knots
    );
    let _ = writeln!(
        out,
        "Protocol: {}.\n",
        match (r.params.protocol, r.params.half_life_frames) {
            (config::Protocol::Paper, _) =>
                "paper (train on the training segment, then test every later frame)".to_owned(),
            (config::Protocol::Online, h) if h > 0.0 => format!(
                "online (every later frame scanned with the model learned from all the frames before it; the histogram's half-life {h} frames)"
            ),
            (config::Protocol::Online, _) =>
                "online (every later frame scanned with the model learned from all the frames before it; no forgetting)"
                    .to_owned(),
        }
    );
    let asked = r.params.decision;
    let _ = writeln!(
        out,
        "Free-space rule: {}{}.\n",
        match r.decision_used {
            config::Decision::OneClass => "one-class (P = c / T ≥ θ, eq. 5)".to_owned(),
            config::Decision::TwoClass => format!(
                "two-class (floor likelihood ≥ {} × obstacle likelihood, {} obstacle pixels)",
                r.params.obstacle_prior_ratio, r.obstacle_pixels
            ),
        },
        if asked != r.decision_used {
            format!(
                " — the two-class rule was asked for, but only {} obstacle pixels were collected (fewer than {}): fell back to the one-class rule",
                r.obstacle_pixels, r.params.min_obstacle_pixels
            )
        } else {
            String::new()
        }
    );
}

/// The automatic choice of colour space, rule and θ, with every candidate's score.
fn write_auto_choice(out: &mut String, r: &AccuracyReport) {
    let Some(auto) = &r.auto else { return };
    let name = rangefinder::selection::Candidate::describe;
    let _ = writeln!(
        out,
        "## Automatic parameters\n\nChosen on {} held-back training frames (mean range error against the laser, misses and inventions counted): **{}**, {:.2} cm.\n",
        auto.held_back_frames,
        name(&auto.chosen),
        auto.score_m * 100.0
    );
    let _ = writeln!(
        out,
        "| candidate | score | under other light | hits |\n|---|---|---|---|"
    );
    for c in &auto.candidates {
        let score = match (&c.score_m, &c.failure) {
            (Some(m), _) => format!("{:.2} cm", m * 100.0),
            (None, Some(why)) => format!("out: {why}"),
            (None, None) => "out".to_owned(),
        };
        let relit = c
            .relit_score_m
            .map_or("–".to_owned(), |m| format!("{:.2} cm", m * 100.0));
        let hits = c.hits.map_or("–".to_owned(), |h| h.to_string());
        let _ = writeln!(out, "| {} | {score} | {relit} | {hits} |", name(&c.candidate));
    }
    let _ = writeln!(out);
}

/// Tables 2–4 against the laser, for each range model, with the paper's row.
fn write_tables_2_to_4(out: &mut String, r: &AccuracyReport) {
    let p = paper_figures(&r.world);
    for (title, model) in [
        ("eq. 6 (the paper's range model)", &r.eq6),
        ("calibrated lookup table", &r.lookup),
    ] {
        let s = &model.vs_laser;
        let _ = writeln!(out, "## Tables 2–4 against the laser — {title}\n");
        let _ = writeln!(
            out,
            "| | differences ≤ −1 m | differences ≥ 1 m | \\|difference\\| ≥ 2.5 m | skewness of differences | skewness of laser data | measurements | avg abs difference | avg % difference |"
        );
        let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|");
        let _ = writeln!(
            out,
            "| here | {} | {} | {:.2} % | {:.4} | {:.4} | {} | {:.4} m | {:.3} % |",
            s.le_minus_1m,
            s.ge_1m,
            s.abs_ge_2_5m_pct,
            s.skewness_differences,
            s.skewness_reference,
            s.measurements,
            s.mean_abs_m,
            s.mean_abs_pct
        );
        let _ = writeln!(
            out,
            "| paper | {} | {} | {} % | {} | {} | {} | {} m | {} % |\n",
            paper(p, |p| p.le_minus_1m),
            paper(p, |p| p.ge_1m),
            paper(p, |p| p.ge_2_5m_pct),
            paper(p, |p| p.skewness_differences),
            paper(p, |p| p.skewness_laser),
            paper(p, |p| p.measurements),
            paper(p, |p| p.mean_abs_m),
            paper(p, |p| p.mean_abs_pct)
        );
        let [hit, max, min, rejected] = model.flags;
        let _ = writeln!(
            out,
            "Beam flags on the compared bearings: {hit} hit, {max} max range, {min} min range, {rejected} rejected.\n"
        );
    }
}

/// Every statistic against the laser and against the ground truth.
fn write_all_statistics(out: &mut String, r: &AccuracyReport) {
    let _ = writeln!(
        out,
        "## All statistics, against the laser and against the ground truth\n"
    );
    let _ = writeln!(
        out,
        "The laser is not the truth: it looks through the empty cabinet and through holes in hedges, and misses obstacles below its scan plane. The ground truth is the simulator's first obstacle boundary at floor level on the same bearing. \"Trimmed\" keeps \\|d\\| < 1 m, as the paper's figure 9 does.\n"
    );
    let _ = writeln!(
        out,
        "| model vs reference | measurements | avg abs | avg % | median abs | mean (bias) | trimmed n | trimmed avg abs | trimmed avg % |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|");
    stats_rows(out, "eq. 6 vs laser", &r.eq6.vs_laser);
    stats_rows(out, "eq. 6 vs truth", &r.eq6.vs_truth);
    stats_rows(out, "lookup vs laser", &r.lookup.vs_laser);
    stats_rows(out, "lookup vs truth", &r.lookup.vs_truth);
}

/// Pixel classification against the renderer's labels.
fn write_classification(out: &mut String, r: &AccuracyReport) {
    let c = &r.params;
    let cl = &r.classification;
    let _ = writeln!(
        out,
        "\n## Pixel classification (θ = {}) against the renderer's labels\n",
        c.theta()
    );
    let _ = writeln!(
        out,
        "Over every evaluated frame's pixels whose ray meets the floor within {} m: free-space precision {:.4}, recall {:.4}; obstacle pixels classified non-free {:.4} ({} true free, {} false free, {} missed free, {} true obstacle).\n",
        c.max_range_m,
        cl.precision(),
        cl.recall(),
        cl.obstacle_recall(),
        cl.true_free,
        cl.false_free,
        cl.missed_free,
        cl.true_obstacle
    );
}

/// The list of figures written beside the report.
fn write_figure_list(out: &mut String) {
    let _ = writeln!(out, "## Figures\n");
    let _ = writeln!(
        out,
        "- `fig9_histogram_{{eq6,lookup}}.png`: histogram of laser − omnicam within ±1 m, 2 cm bins (x: metres, y: count)."
    );
    let _ = writeln!(
        out,
        "- `fig10_difference_vs_distance_{{eq6,lookup}}.png`: 2-D histogram, x = laser distance 0–4 m, y = laser − omnicam −1…2.5 m, darker = more beams (log scale, key in the legend)."
    );
    let _ = writeln!(
        out,
        "- `fig1_{{a_birdseye_fov,b_laser_free,c_training}}.png`: figure 1 for the middle training frame."
    );
}
