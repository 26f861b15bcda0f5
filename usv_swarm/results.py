"""Mission results: summary.json from the boats side and the planner reports, and the run's
files written together.

Every run ends with a status: `complete` (it reached its duration), `interrupted` (a stop
was requested: SIGINT/SIGTERM) or `failed` (an error, a lost participant, a silent one, boats
that never got ready), with a `reason` for the last two. The `interrupted` flag of older
summaries stays, true exactly when the status is `interrupted`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from bridge.link_accounting import merge_link_columns
from usv_swarm import __version__
from usv_swarm.boats_side import BoatsSide
from usv_swarm.mission_config import MissionConfig
from usv_swarm.planner_side import tracking_metrics
from usv_swarm.recorder import merge_planner_rows, write_run

#: Rejections that are the run's own emulation (a radio frame check), not hostile input.
EMULATED_REASONS = ("link_corrupted",)


def merge_rejections(reports: list[dict]) -> dict[str, dict[str, int]]:
    """Rejected data-plane samples per stream and reason, summed over planner reports."""
    out: dict[str, dict[str, int]] = {}
    for r in reports:
        for stream, reasons in r.get("rejected", {}).items():
            per = out.setdefault(stream, {})
            for reason, n in reasons.items():
                per[reason] = per.get(reason, 0) + n
    return {stream: dict(sorted(per.items())) for stream, per in sorted(out.items())}


@dataclass(frozen=True)
class RunEnd:
    """How a run ended: its status and, unless complete, why."""

    status: Literal["complete", "interrupted", "failed"] = "complete"
    reason: str = ""


def failed_by(exc: BaseException) -> RunEnd:
    """A run ended by an exception: its type, message and where it was raised."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    where = f" (at {Path(tb.tb_frame.f_code.co_filename).name}:{tb.tb_lineno})" if tb is not None else ""
    return RunEnd("failed", f"{type(exc).__name__}: {exc}{where}")


EXIT_CODES = {"complete": 0, "failed": 1, "interrupted": 130}  # `usv-swarm run`'s exit status


def summarise(cfg: MissionConfig, boats: BoatsSide, reports: list[dict], sim_s: float, end: RunEnd) -> dict:
    """summary.json from the boats side and the planner reports (one, or one per process)."""
    conv = [c for r in reports for c in r["converged_at"]]
    converged = None if (not conv or any(c is None for c in conv)) else max(conv)
    msgs = [r["messages"] for r in reports]
    rejected = merge_rejections(reports)
    return {
        "name": cfg.name, "seed": cfg.seed, "mode": cfg.mode, "status": end.status, "reason": end.reason,
        "interrupted": end.status == "interrupted",
        "usv_swarm_version": __version__,
        #: data-plane inputs refused by validation (bounds, keys, garbage); a clean run has 0
        "inputs_rejected": sum(n for per in rejected.values() for reason, n in per.items()
                               if reason not in EMULATED_REASONS),
        "sim_time_s": sim_s, "iterations": len(boats.recorder.rows),
        "boats": [{"sysid": s, "radius_m": float(r), "max_speed_mps": boats.specs[s].max_speed_mps}
                  for s, r in zip(boats.sysids, boats.world.sensors.radius_m)],
        "targets": len(boats.world.targets),
        **({"faults": boats.faults_report()} if cfg.faults else {}),
        "metrics": {**boats.recorder.metrics(), **tracking_metrics(reports, len(boats.world.targets)),
                    "convergence_iteration": converged,
                    "convergence_time_s": None if converged is None else converged * cfg.planner.iteration_s},
        "messages": {"dataplane_published": sum(m[0] for m in msgs), "dataplane_received": sum(m[1] for m in msgs),
                     "dataplane_lost": sum(m[2] for m in msgs),
                     "dataplane_rejected": rejected,
                     "dataplane_restarts": sum(r.get("restarts", 0) for r in reports),
                     # faults: samples a radio that was down did not send, or did not hear
                     "dataplane_muted": sum(r["radio_down"][0] for r in reports)
                     + sum(c["muted"] for c in boats.plane.snapshot().values()),
                     "dataplane_unheard": sum(r["radio_down"][1] for r in reports),
                     "mavlink_frames_out": sum(r["frames_out"] for r in reports),
                     "mavlink_frames_in": sum(r["frames_in"] for r in reports),
                     "setpoints_sent": sum(r["setpoints_sent"] for r in reports),
                     "target_not_received": sum(r["target_not_received"] for r in reports)},
    }


def write_results(out: Path, cfg: MissionConfig, boats: BoatsSide, reports: list[dict], sim_s: float,
                  end: RunEnd, wall_s: float, extra: dict, wall_extra: dict | None = None,
                  link_columns: list[dict] | None = None) -> dict:
    """Summarise and write the run directory; `wall_extra` joins summary.json `wall`, the
    figures of how the run ran (they differ between deployments of the same run);
    `link_columns`, iteration by iteration, the figures of links emulated outside the
    planners' processes, added to theirs."""
    summary = summarise(cfg, boats, reports, sim_s, end)
    summary.update(extra)
    summary["wall"] = {"seconds": round(wall_s, 3), "realtime_factor": round(sim_s / max(wall_s, 1e-9), 2),
                       **(wall_extra or {})}
    rows = merge_planner_rows([r["rows"] for r in reports])
    if link_columns:
        rows = [{**r, **merge_link_columns([r, c])} for r, c in zip(rows, link_columns)] + rows[len(link_columns):]
    tracks = sorted((row for r in reports for row in r["track_rows"]), key=lambda row: (row[0], row[1], row[2]))
    assignments = sorted((row for r in reports for row in r.get("assignment_rows", [])), key=lambda row: (row[0], row[1]))
    write_run(out, boats.recorder, rows, tracks, summary, assignments)
    return summary
