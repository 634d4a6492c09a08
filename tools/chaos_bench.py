#!/usr/bin/env python3
"""Chaos over the whole fleet (issue 13): runs `omnirange run --chaos random:K:SEED` for several
seeds and tabulates, per trial, the kills, scans published / merged / lost / refused as
duplicates, and the restart times (kill until the new instance is ready, i.e. connected).

    cargo build --release -p omnirange
    python3 tools/chaos_bench.py --trials 10 --kills 3 --out /tmp/chaos [--scenario FILE] [--pacing real_time]

"Lost" here counts every robot, the killed ones too (published by any instance, not merged).
Writes OUT/chaos_bench.md and .json; exits 1 if any trial lost a scan or failed.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--exe", default="target/release/omnirange")
    p.add_argument("--scenario", help="default: the shipped scenarios/fleet.toml")
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--kills", type=int, default=3)
    p.add_argument("--first-seed", type=int, default=1)
    p.add_argument("--pacing", default="real_time", help="real_time keeps the kills mid-route")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.trials):
        out = os.path.join(args.out, f"trial_{seed}")
        cmd = [args.exe, "run", "--quiet", "--out", out, "--chaos", f"random:{args.kills}:{seed}", "--pacing", args.pacing]
        if args.scenario:
            cmd.insert(2, args.scenario)
        done = subprocess.run(cmd, capture_output=True, text=True)
        row = {"seed": seed, "exit": done.returncode}
        try:
            with open(os.path.join(out, "summary.json")) as f:
                s = json.load(f)
        except OSError:
            row["error"] = done.stderr[-400:]
            rows.append(row)
            print(f"seed {seed}: no summary ({done.returncode})", file=sys.stderr)
            continue
        published = sum(r["scans_published"] for r in s["robots"])
        merged = sum(r["scans_merged"] for r in s["robots"])
        lost = sum(max(0, r["scans_published"] - r["scans_merged"]) for r in s["robots"])
        row.update({
            "kills": [r["service"] for r in s["restarts"]],
            "restart_s": [r["restart_s"] for r in s["restarts"]],
            "published": published,
            "merged": merged,
            "lost": lost,
            "extra": sum(max(0, r["scans_merged"] - r["scans_published"]) for r in s["robots"]),
            "duplicates_refused": s.get("refused_by_reason", {}).get("duplicate", 0),
            "merged_f1": (s.get("merged_map") or {}).get("occupied_f1"),
        })
        rows.append(row)
        print(f"seed {seed}: exit {done.returncode}, kills {row['kills']}, published {published}, merged {merged}, lost {lost}", file=sys.stderr)
    restarts = [t for r in rows for t in r.get("restart_s", [])]
    lines = [
        f"# Chaos bench: {args.trials} trials × {args.kills} random kills ({args.pacing})", "",
        "| seed | exit | kills | published | merged | lost | extra | duplicates refused | restart s (max) | merged F1 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "kills" not in r:
            lines.append(f"| {r['seed']} | {r['exit']} | no summary | | | | | | | |")
            continue
        f1 = f"{r['merged_f1']:.3f}" if r["merged_f1"] is not None else "–"
        lines.append(f"| {r['seed']} | {r['exit']} | {', '.join(r['kills'])} | {r['published']} | {r['merged']} | {r['lost']} | {r['extra']} | "
                     f"{r['duplicates_refused']} | {max(r['restart_s'], default=0):.2f} | {f1} |")
    if restarts:
        lines += ["", f"Restarts: {len(restarts)}; kill → ready (connected) p50 {statistics.median(restarts):.2f} s, max {max(restarts):.2f} s.",
                  f"Scans lost over all trials: {sum(r.get('lost', 0) for r in rows)}; failed trials: {sum(1 for r in rows if r['exit'] != 0)}."]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(args.out, "chaos_bench.md"), "w") as f:
        f.write(text)
    with open(os.path.join(args.out, "chaos_bench.json"), "w") as f:
        json.dump(rows, f, indent=1)
    print(text)
    bad = any(r["exit"] != 0 or r.get("lost", 1) > 0 for r in rows)
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
