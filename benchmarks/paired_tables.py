"""A sweep's paired.csv as Markdown tables, as docs/results.md shows the radio sweep: each
cell's change against the baseline of the same seed, mean +- 95 % CI over the pairs, in
bold where the CI excludes zero (an effect). One table per value of the swept parameters
that are not `--keys` (the radio sweep: one per mode); the key columns label the rows.

    python benchmarks/paired_tables.py runs/sweep_loss_latency \
        [--keys radio.loss_prob radio.delay_s] [--labels radio.loss_prob=loss "radio.delay_s=delay (s)"]
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

#: (paired.csv metric, column title, decimals), those the sweep has in this order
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


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _label(text: str) -> str:
    """A swept value as the page writes it: numbers without trailing zeros (0.0 -> 0)."""
    number = _number(text)
    return text if number is None else f"{number:g}"


def _order(values: list[str]) -> list:
    """Numbers by value, text after them, alphabetically."""
    return [(0, n, "") if (n := _number(v)) is not None else (1, 0.0, v) for v in values]


def tables(rows: list[dict], results: list[dict], varied: list[str], keys: list[str],
           labels: dict[str, str]) -> str:
    """One table per combination of the varied parameters not in `keys`. The delivered
    column is the cell's own mean ratio (results.csv), not a change."""
    columns = [c for c in COLUMNS if rows and "d_" + c[0] in rows[0]]
    split = [p for p in varied if p not in keys]
    out = []
    for group in dict.fromkeys(tuple(r[p] for p in split) for r in rows):
        members = [r for r in rows if tuple(r[p] for p in split) == group]
        title = ", ".join(f"{labels.get(p, p)} {v}" for p, v in zip(split, group))
        out.append(f"**{title or 'all runs'}**, change against the baseline:\n")
        out.append("| " + " | ".join([*(labels.get(k, k) for k in keys), *(t for _, t, _ in columns)]) + " |")
        out.append("|" + "---|" * (len(keys) + len(columns)))
        for r in sorted(members, key=lambda r: _order([r[k] for k in keys])):
            same = [x for x in results if all(x[p] == r[p] for p in varied)]
            values = []
            for metric, _, digits in columns:
                if metric == "link_delivery_ratio":
                    ratios = [v for x in same if (v := _number(x.get(metric, ""))) is not None and not math.isnan(v)]
                    values.append(f"{sum(ratios) / len(ratios):.{digits}f}" if ratios else "–")
                else:
                    values.append(cell(float(r["d_" + metric]), float(r["d_" + metric + "_ci95"]), digits))
            out.append("| " + " | ".join([*(_label(r[k]) for k in keys), *values]) + " |")
        out.append("")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dir", type=Path)
    ap.add_argument("--keys", nargs="+", default=["radio.loss_prob", "radio.delay_s"],
                    help="swept parameters that label the rows (the others split the tables)")
    ap.add_argument("--labels", nargs="*", default=[], metavar="PARAM=TITLE", help="column titles for parameters")
    args = ap.parse_args()
    with open(args.sweep_dir / "paired.csv", newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        varied = list(reader.fieldnames[:reader.fieldnames.index("pairs")])
    unknown = [k for k in args.keys if k not in varied]
    if unknown:
        ap.error(f"--keys {', '.join(unknown)}: not swept (paired.csv has {', '.join(varied)})")
    with open(args.sweep_dir / "results.csv", newline="") as f:
        results = list(csv.DictReader(f))
    if any("=" not in item for item in args.labels):
        ap.error("--labels: expected PARAM=TITLE items")
    labels = dict(item.split("=", 1) for item in args.labels)
    print(tables(rows, results, varied, args.keys, labels))


if __name__ == "__main__":
    main()
