//! Plots the aggregator shift bench's CSV (`cargo bench -p service_cores --bench
//! aggregator_shift`, issue 29): resident memory over the simulated hours, and the merge cost
//! p50 / p99 of each span, as two PNGs.
//! Run: `cargo run --release -p omnirange --example plot_shift -- CSV OUT_PREFIX`
//! (writes `OUT_PREFIX_rss.png` and `OUT_PREFIX_merge_cost.png`).
#![allow(clippy::print_stdout)] // an example: printing where it wrote is its job

use anyhow::{Context, Result, bail};
use eval::plot::{Labels, LegendAt, Series, XAxis, lines};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [csv, prefix] = args.as_slice() else {
        bail!("usage: plot_shift CSV OUT_PREFIX");
    };
    let text = std::fs::read_to_string(csv).with_context(|| format!("reading {csv}"))?;
    let mut lines_of = text.lines();
    let header: Vec<&str> = lines_of.next().context("empty CSV")?.split(',').collect();
    let column = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{csv}: no column {name}"))
    };
    let rows: Vec<Vec<f64>> = (lines_of.enumerate())
        .map(|(i, l)| {
            (l.split(',').map(str::parse::<f64>).collect::<Result<Vec<_>, _>>())
                .with_context(|| format!("{csv}:{}: not numbers", i + 2))
        })
        .collect::<Result<_>>()?;
    let series = |name: &str, label: &str| -> Result<Series> {
        let (x, y) = (column("hour")?, column(name)?);
        Ok(Series {
            name: label.to_owned(),
            points: rows.iter().map(|r| (r[x], r[y])).collect(),
        })
    };
    let rss = lines(
        Labels {
            title: "Aggregator resident memory over a shift",
            x: "simulated time (h)",
            y: "MiB",
        },
        &[
            series("rss_mib", "resident now")?,
            series("peak_rss_mib", "peak so far")?,
        ],
        XAxis::Linear,
        None,
        LegendAt::LowerRight,
    )?;
    let cost = lines(
        Labels {
            title: "Merge cost per span",
            x: "simulated time (h)",
            y: "ms",
        },
        &[series("merge_p50_ms", "p50")?, series("merge_p99_ms", "p99")?],
        XAxis::Linear,
        None,
        LegendAt::UpperLeft,
    )?;
    for (image, name) in [(rss, "rss"), (cost, "merge_cost")] {
        let path = format!("{prefix}_{name}.png");
        image.save(&path).with_context(|| format!("writing {path}"))?;
        println!("{path}");
    }
    Ok(())
}
