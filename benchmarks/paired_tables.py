"""A sweep's paired.csv as the Markdown tables of docs/results.md: per mode, each cell's
change against the baseline of the same seed, mean +- 95 % CI over the pairs, in bold where
the CI excludes zero (an effect).

    python benchmarks/paired_tables.py runs/sweep_loss_latency [--keys radio.loss_prob radio.delay_s]
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

#: (paired.csv metric, column title, decimals): the radio sweep's columns
COLUMNS = (("link_delivery_ratio", "delivered", 2), ("coverage_final", "Δ coverage", 2),
           ("mean_distance_m", "Δ mean distance (m)", 1), ("gospa_mean_m", "Δ GOSPA (m)", 1),
           ("targets_never_tracked", "Δ targets never tracked", 1), ("exploitation_mean", "Δ exploitation", 2))


def cell(mean: float, half: float, digits: int) -> str:
    """'+0.12 ± 0.05', bold when the interval excludes zero; '−' is a minus sign."""
    if math.isnan(mean):
        return "–"
    text = f"{mean:+.{digits}f}".replace("-", "−")
    if math.isnan(half):
        return text
    text += f" ± {half:.{digits}f}"
    return f"**{text}**" if abs(mean) > half else text


def tables(rows: list[dict], results: list[dict], keys: list[str]) -> str:
    """One table per mode, of the `COLUMNS` the sweep has. The delivered column is the
    cell's own mean ratio (from results.csv), not a change."""
    columns = [c for c in COLUMNS if rows and "d_" + c[0] in rows[0]]
    out = []
    for mode in dict.fromkeys(r["mode"] for r in rows):
        out.append(f"**{mode}**, change against the baseline:\n")
        out.append("| " + " | ".join([*keys, *(title for _, title, _ in columns)]) + " |")
        out.append("|" + "---|" * (len(keys) + len(columns)))
        for r in sorted((r for r in rows if r["mode"] == mode), key=lambda r: [float(r[k]) for k in keys]):
            same = [x for x in results if x["mode"] == mode and all(x[k] == r[k] for k in keys)]
            values = []
            for metric, _, digits in columns:
                if metric == "link_delivery_ratio":
                    ratios = [float(x[metric]) for x in same if x[metric] not in ("", "nan")]
                    values.append(f"{sum(ratios) / len(ratios):.{digits}f}" if ratios else "–")
                else:
                    values.append(cell(float(r["d_" + metric]), float(r["d_" + metric + "_ci95"]), digits))
            out.append("| " + " | ".join([*(r[k] for k in keys), *values]) + " |")
        out.append("")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dir", type=Path)
    ap.add_argument("--keys", nargs="+", default=["radio.loss_prob", "radio.delay_s"])
    args = ap.parse_args()
    with open(args.sweep_dir / "paired.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    with open(args.sweep_dir / "results.csv", newline="") as f:
        results = list(csv.DictReader(f))
    print(tables(rows, results, args.keys))


if __name__ == "__main__":
    main()
