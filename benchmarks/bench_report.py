"""report.html, mission.gif and the live view on `configs/paper_20_targets.yaml` (20 boats,
20 targets, 600 s). Targets: report.html under 5 MB, open in headless Chromium under 3 s;
the live view costs under 5 % of the run's wall time.

- size and build time of report.html, and of mission.gif, from the run's files;
- open time: a fresh headless Chromium loads report.html from disk until the Bokeh document
  is idle (every plot rendered), `performance.now()` in the page, the median of `--opens`;
  beside it, in turn with it, the same for a reference page (Bokeh's own floor: one
  figure with a line and a slider, inlined the same way), since on a shared machine the absolute time
  says more about the neighbours than about the page;
- live view: the same run with no view (`off`), with the view served and nobody watching
  (`served`), and with a headless Chromium watching it all along (`watched`), interleaved
  `--repeats` times. Wall time (summary.json `wall.seconds`, the fastest of each kind) is
  reported, but on a shared machine its noise is larger than 5 %; so the view's own work is
  measured too, as CPU seconds: the run's calls to `iteration` (on the run's thread), the
  server's answers (on its threads, holding the GIL the run needs), and the watching
  browser's processes (/proc). Its cost is that CPU as a share of the run's, the largest
  over the repeats.

    PYTHONPATH=. python benchmarks/bench_report.py [--duration-s S] [--live-duration-s S] [--repeats N] [--opens N]

(PYTHONPATH: it opens the browser as the tests do, with `tests/browser.py`.)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

import yaml
from bokeh.embed import file_html
from bokeh.layouts import column
from bokeh.models import Slider
from bokeh.plotting import figure
from bokeh.resources import INLINE

from bridge.area import AreaConfig
from bridge.clock import Stopwatch
from bridge.config import from_dict, load_yaml
from tests.browser import chromium
from usv_swarm.inprocess import run_mission
from usv_swarm.live import LiveView
from usv_swarm.mission_config import MissionConfig
from usv_swarm.mission_gif import draw_mission_gif
from usv_swarm.replay import metric_series, read_csv, read_replay
from usv_swarm.report import page_info, write_report

ROOT = Path(__file__).resolve().parents[1]
IDLE_JS = "window.Bokeh && Bokeh.documents.length > 0 && Bokeh.documents[0].is_idle"


def build(run: Path) -> dict:
    """report.html and mission.gif from the run's files: seconds and bytes."""
    watch = Stopwatch()
    summary = json.loads((run / "summary.json").read_text())
    area = from_dict(AreaConfig, yaml.safe_load((run / "scenario.yaml").read_text())["world"]["area"])
    radius = {b["sysid"]: b["radius_m"] for b in summary["boats"]}
    replay = read_replay(run, read_csv(run / "truth.csv"), radius)
    series = metric_series(read_csv(run / "timeseries.csv"))
    read_s = watch.elapsed_s
    path = write_report(run, replay, series, page_info(summary["name"], summary["seed"], summary["mode"],
                                                       list(radius), area, series), summary)
    report_s = watch.elapsed_s - read_s
    gif = draw_mission_gif(replay, area, run / "figures" / "mission.gif")
    return {"read_s": round(read_s, 2), "report_build_s": round(report_s, 2),
            "report_mb": round(path.stat().st_size / 1e6, 2), "frames": replay.frames, "stride": replay.stride,
            "gif_build_s": round(watch.elapsed_s - read_s - report_s, 2),
            "gif_kb": round(gif.stat().st_size / 1e3)}


def open_time(report: Path, profile: Path) -> dict:
    """Seconds from navigation to an idle Bokeh document, in a fresh browser profile, and the
    CPU seconds the browser spent on it (what the open costs when a core is free)."""
    with chromium(profile) as b:
        cpu0 = _browser_cpu_s(profile)
        b.page.goto(report.as_uri())
        b.page.wait_for_function(IDLE_JS, timeout=120_000)
        in_page_s = b.page.evaluate("() => performance.now()") / 1e3
        cpu = _browser_cpu_s(profile) - cpu0
        assert not b.errors and not b.blocked, (b.errors, b.blocked)
    return {"open_s": round(in_page_s, 2), "cpu_s": round(cpu, 2)}


def _cpu_s() -> float:
    use = resource.getrusage(resource.RUSAGE_SELF)
    return use.ru_utime + use.ru_stime


def _browser_cpu_s(profile: Path) -> float:
    """CPU seconds of the Chromium started on `profile` and every process under it (/proc)."""
    stat, cmd = {}, {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            cmd[int(pid)] = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
        except OSError:  # it ended meanwhile
            continue
        stat[int(pid)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK"))
    tree = {p for p, c in cmd.items() if f"--user-data-dir={profile}" in c and "--type=" not in c}
    grew = True
    while grew:
        more = {p for p, (ppid, _) in stat.items() if ppid in tree} - tree
        tree |= more
        grew = bool(more)
    return sum(stat[p][1] for p in tree if p in stat)


def _thread_cpu_s() -> float:
    return time.thread_time()  # CLOCK_THREAD_CPUTIME_ID: nanoseconds (rusage counts in ticks)


class MeteredView(LiveView):
    """The live view, adding up the CPU its own work takes on whichever thread does it."""

    def __init__(self, cfg: MissionConfig) -> None:
        super().__init__(cfg)
        self.cpu_s = 0.0
        self.requests = 0

    def iteration(self, record) -> None:
        t0 = _thread_cpu_s()
        super().iteration(record)
        self.cpu_s += _thread_cpu_s() - t0

    def _serve(self, req) -> None:
        t0 = _thread_cpu_s()
        super()._serve(req)
        self.cpu_s += _thread_cpu_s() - t0
        self.requests += 1


def watch(url: str, profile: str, ready, result) -> None:
    """A watcher process: a headless Chromium on the live page until the run has finished.
    Its own process, so that Playwright's routing (which runs in the Python that drives the
    browser) keeps answering while the run holds the benchmark's process."""
    with chromium(Path(profile), allow=(url.rstrip("/"),)) as b:
        b.page.goto(url)
        b.page.wait_for_function(IDLE_JS, timeout=120_000)
        ready.set()
        b.page.wait_for_function("Bokeh.documents[0].get_model_by_name('status').text.includes('finished')",
                                 timeout=3_600_000, polling=500)
        frames = b.page.evaluate("() => Bokeh.documents[0].get_model_by_name('frames').data.time_s.length")
        result.put({"frames": frames, "errors": b.errors, "blocked": b.blocked})


def live_run(cfg: MissionConfig, out: Path, mode: str, profile: Path) -> dict:
    """Wall and CPU seconds of the run with no view (`off`), an unwatched view (`served`) or a
    view a headless Chromium watches (`watched`); with a view, the CPU seconds of its own
    work, and of the watching browser."""
    if mode == "off":
        cpu0 = _cpu_s()
        return {"wall_s": run_mission(cfg, out, figures=False)["wall"]["seconds"], "cpu_s": _cpu_s() - cpu0}
    view = MeteredView(cfg)
    try:
        if mode == "served":
            cpu0 = _cpu_s()
            wall = run_mission(cfg, out, figures=False, observer=view)["wall"]["seconds"]
            return {"wall_s": wall, "cpu_s": _cpu_s() - cpu0, "view_cpu_s": view.cpu_s}
        ctx = mp.get_context("spawn")
        ready, result = ctx.Event(), ctx.Queue()
        watcher = ctx.Process(target=watch, args=(view.url, str(profile), ready, result))
        watcher.start()
        assert ready.wait(180), "the watching browser never loaded the page"
        view.cpu_s, view.requests = 0.0, 0  # serving the page itself is before the run
        cpu0, browser0 = _cpu_s(), _browser_cpu_s(profile)
        wall = run_mission(cfg, out, figures=False, observer=view)["wall"]["seconds"]
        cpu, browser, view_cpu = _cpu_s() - cpu0, _browser_cpu_s(profile) - browser0, view.cpu_s
        seen = result.get(timeout=300)
        watcher.join(60)
        assert seen["frames"] == round(cfg.duration_s / cfg.planner.iteration_s), seen
        assert not seen["errors"] and not seen["blocked"], seen
        return {"wall_s": wall, "cpu_s": cpu, "view_cpu_s": view_cpu, "browser_cpu_s": browser,
                "polls": view.requests}
    finally:
        view.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=None, help="override the 600 s")
    ap.add_argument("--live-duration-s", type=float, default=None,
                    help="the live-view runs' duration (default: the report run's)")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each live-view kind (default 2; 0: none)")
    ap.add_argument("--opens", type=int, default=3, help="browser opens of report.html (default 3)")
    args = ap.parse_args()
    cfg = load_yaml(ROOT / "configs" / "paper_20_targets.yaml", MissionConfig)
    if args.duration_s:
        cfg = dataclasses.replace(cfg, duration_s=args.duration_s)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run = tmp / "run"
        run_mission(cfg, run, figures=False)
        built = build(run)
        print(json.dumps(built), flush=True)
        reference, floor = tmp / "reference.html", figure(width=300, height=300, tools="")
        floor.line([0, 1], [0, 1])
        reference.write_text(file_html(column(floor, Slider(start=0, end=1, value=0, step=1)), INLINE, "reference"))
        opens, refs = [], []
        for i in range(args.opens):
            opens.append(open_time(run / "report.html", tmp / f"profile-open-{i}"))
            refs.append(open_time(reference, tmp / f"profile-ref-{i}"))
        median = lambda rows, k: statistics.median(o[k] for o in rows)  # noqa: E731
        print(json.dumps({"open_s_median": median(opens, "open_s"), "open_cpu_s_median": median(opens, "cpu_s"),
                          "reference_open_s_median": median(refs, "open_s"),
                          "reference_cpu_s_median": median(refs, "cpu_s"), "opens": opens, "references": refs}),
              flush=True)
        if args.repeats == 0:
            return
        if args.live_duration_s:
            cfg = dataclasses.replace(cfg, duration_s=args.live_duration_s)
        runs: dict[str, list[dict]] = {"off": [], "served": [], "watched": []}
        for r in range(args.repeats):
            for mode in runs:
                runs[mode].append(live_run(cfg, tmp / f"{mode}-{r}", mode, tmp / f"profile-{mode}-{r}"))
                print(json.dumps({"live": mode, **{k: round(v, 2) for k, v in runs[mode][-1].items()}}), flush=True)
        best_wall = {mode: min(r["wall_s"] for r in rs) for mode, rs in runs.items()}
        print(json.dumps({
            "wall_s_best": best_wall,
            "wall_served_over_off": round(best_wall["served"] / best_wall["off"] - 1, 3),
            "wall_watched_over_off": round(best_wall["watched"] / best_wall["off"] - 1, 3),
            "view_cpu_share_served": round(max(r["view_cpu_s"] / r["cpu_s"] for r in runs["served"]), 4),
            "view_cpu_share_watched": round(max(r["view_cpu_s"] / r["cpu_s"] for r in runs["watched"]), 4),
            "browser_cpu_share_watched": round(max(r["browser_cpu_s"] / r["cpu_s"] for r in runs["watched"]), 4)}))


if __name__ == "__main__":
    main()
