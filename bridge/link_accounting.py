"""Accounting over a run's emulated links: totals per link class (summary.json), figures per
planner iteration (timeseries.csv) and one row per link (links.csv).

A link is a (class, sender, receiver, `LinkEmulator`) entry: the class is `mavlink_up`,
`mavlink_down`, `state`, `tracks` or `detections`; sender and receiver are sysids, None for
the station (the planner's end of a central deployment). `dropped` sums every way a packet
is not delivered: loss, range, outage, the bandwidth queue and the in-flight memory bound; `corrupted` packets are
delivered with a flipped bit and fail the receiver's frame check.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from bridge.linkem import LinkCounters, LinkEmulator

LinkEntry = tuple[str, int | None, int | None, LinkEmulator]
COUNTERS = tuple(LinkCounters().__dict__)
LINK_CSV = ["class", "sender", "receiver", *COUNTERS, "latency_p50_ms", "latency_p90_ms", "latency_p99_ms"]


def dropped(c: LinkCounters) -> int:
    return c.lost + c.queue_drops + c.out_of_range + c.outage_drops + c.in_flight_drops


def _percentiles_ms(lat_us: np.ndarray) -> dict[str, float]:
    if lat_us.size == 0:
        return {}
    p50, p90, p99 = np.percentile(lat_us / 1000.0, (50, 90, 99))
    return {"latency_p50_ms": float(p50), "latency_p90_ms": float(p90), "latency_p99_ms": float(p99)}


def class_totals(entries: Iterable[LinkEntry]) -> dict[str, dict]:
    """Counters summed per class, with `dropped`, the links' count and latency percentiles."""
    by_class: dict[str, list[LinkEmulator]] = {}
    for cls, _, _, em in entries:
        by_class.setdefault(cls, []).append(em)
    out = {}
    for cls in sorted(by_class):
        ems = by_class[cls]
        total = {k: sum(getattr(em.counters, k) for em in ems) for k in COUNTERS}
        total["dropped"] = sum(dropped(em.counters) for em in ems)
        total["links"] = len(ems)
        lat = np.concatenate([np.asarray(em.latencies_us, dtype=float) for em in ems])
        out[cls] = {**total, **_percentiles_ms(lat)}
    return out


def link_rows(entries: Iterable[LinkEntry]) -> list[list]:
    """links.csv rows (`LINK_CSV`), one per link, in (class, sender, receiver) order."""
    rows = []
    for cls, s, r, em in entries:
        lat = _percentiles_ms(np.asarray(em.latencies_us, dtype=float))
        rows.append([cls, "station" if s is None else s, "station" if r is None else r,
                     *(getattr(em.counters, k) for k in COUNTERS),
                     *(lat.get(k, "") for k in LINK_CSV[-3:])])
    return sorted(rows, key=lambda row: (row[0], str(row[1]).zfill(8), str(row[2]).zfill(8)))


@dataclass(frozen=True)
class LinkRecord:
    """A link's counters and latencies without its emulator (to send to another process)."""

    counters: LinkCounters
    latencies_us: np.ndarray


def records(entries: Iterable[LinkEntry]) -> list[tuple[str, int | None, int | None, LinkRecord]]:
    """`entries` with each emulator replaced by its `LinkRecord` (picklable, small)."""
    return [(cls, s, r, LinkRecord(LinkCounters(**vars(em.counters)), np.asarray(em.latencies_us, dtype=np.int64)))
            for cls, s, r, em in entries]


class IterationMeter:
    """Per-iteration link figures: for each class in `classes`, the packets sent, delivered
    and dropped since the previous call and the mean one-way latency of those delivered
    (`link_<class>_sent`, `_delivered`, `_dropped`, `_latency_ms`; NaN with none delivered).
    `_link_<class>_latency_us` carries the integer latency sum, so rows of several
    processes merge exactly (`merge_link_columns`)."""

    def __init__(self, classes: Iterable[str], entries: Callable[[], Iterable[LinkEntry]]) -> None:
        self.classes = tuple(classes)
        self._entries = entries
        self._seen: dict[int, tuple[int, int, int]] = {}  # id(emulator) -> (sent, dropped, delivered)

    def columns(self) -> dict[str, float]:
        acc = {cls: [0, 0, 0, 0] for cls in self.classes}  # sent, delivered, dropped, latency sum (us)
        for cls, _, _, em in self._entries():
            if cls not in acc:
                continue
            sent0, dropped0, delivered0 = self._seen.get(id(em), (0, 0, 0))
            c = em.counters
            a = acc[cls]
            a[0] += c.sent - sent0
            a[1] += c.delivered - delivered0
            a[2] += dropped(c) - dropped0
            a[3] += sum(em.latencies_us[delivered0:])  # exact integer microseconds
            self._seen[id(em)] = (c.sent, dropped(c), c.delivered)
        out: dict[str, float] = {}
        for cls, (sent, delivered, drop, lat_us) in acc.items():
            out[f"link_{cls}_sent"] = sent
            out[f"link_{cls}_delivered"] = delivered
            out[f"link_{cls}_dropped"] = drop
            out[f"_link_{cls}_latency_us"] = lat_us
        return latency_columns(out, self.classes)


def latency_columns(row: dict, classes: Iterable[str]) -> dict:
    """`row` with each class's `link_<class>_latency_ms` from its integer latency sum."""
    for cls in classes:
        n = row[f"link_{cls}_delivered"]
        row[f"link_{cls}_latency_ms"] = row[f"_link_{cls}_latency_us"] / n / 1000.0 if n else float("nan")
    return row


def merge_link_columns(rows: list[dict]) -> dict:
    """One iteration's link columns of several processes: counts and latency sums added,
    mean latencies recomputed."""
    keys = [k for k in rows[0] if (k.startswith("link_") or k.startswith("_link_")) and not k.endswith("_latency_ms")]
    merged = {k: sum(r[k] for r in rows) for k in keys}
    classes = [k[len("_link_"):-len("_latency_us")] for k in keys if k.startswith("_link_")]
    return latency_columns(merged, classes)
