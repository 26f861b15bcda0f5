"""The live view (`usv-swarm run ... --view [PORT]`): report.html's page served on 127.0.0.1
while the run goes, filling in as it flies.

A small standard-library HTTP server on its own thread serves
- `/`: the page, built once with no frames, which polls
- `/frames?since=N&client=C`: the frames after the N the page holds (at most `CHUNK_FRAMES`
  at a time, `more` saying whether others wait), the metric rows, a status line, and once the
  run has finished its summary table and `done`.

The run tells the view after each planner iteration (`RunObserver.iteration`), which only
notes how many rows are complete: the rows are turned into frames on the server's thread,
when a page asks, at most once per poll (the page polls every `report.LIVE_POLL_MS`). So the
run pays almost nothing when nobody watches, and a bounded amount when someone does.
"""

from __future__ import annotations

import json
import math
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlsplit

import numpy as np

from usv_swarm.mission_config import MissionConfig
from usv_swarm.recorder import ASSIGNMENTS_CSV, TIMESERIES, TRACKS_CSV, TRUTH_CSV
from usv_swarm.replay import PICTURE_CENTRAL, Replay, build_replay, columns, metric_series
from usv_swarm.report import PageInfo, build_page, frames_json, summary_html
from usv_swarm.run_observer import RunRecord

CHUNK_FRAMES = 200  # frames per answer: a page that joins late catches up in a few polls
LINGER_S = 3.0  # on close, how long to wait for watching pages to fetch the last frames


class LiveView:
    """A RunObserver serving the run's page and frames on `host`:`port` (0: a free port);
    `url` is where to point a browser. Close it when the run is done."""

    def __init__(self, cfg: MissionConfig, port: int = 0, host: str = "127.0.0.1") -> None:
        self.cfg = cfg
        self._lock = threading.Condition()
        self._record: RunRecord | None = None
        self._complete = (0, 0, 0, 0)  # truth, track, assignment rows and iterations told complete
        self._done_at = (0, 0, 0, 0)  # what has been turned into frames
        self._frames: list[dict] = []  # one JSON-ready dict per frame
        self._summary: str | None = None
        self._clients: dict[str, bool] = {}  # client id -> has it seen the finished run
        self._iterations = math.ceil(cfg.duration_s / cfg.planner.iteration_s)
        delivery = ("dataplane", *cfg.emulated_classes())
        self._series_keys = list(metric_series(_empty_timeseries(delivery[1:])))
        info = PageInfo(f"{cfg.name} seed {cfg.seed}: usv-swarm run (live)", cfg.world.area,
                        (PICTURE_CENTRAL,) if cfg.mode == "central" else tuple(cfg.sysids()), delivery)
        self._page = build_page(Replay.empty(), {k: np.zeros(0) for k in self._series_keys}, info,
                                "<i>the summary appears when the run has finished</i>", live=True).encode()
        view = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                view._serve(self)

            def log_message(self, format: str, *args) -> None:  # noqa: A002  (the base class's name)
                pass

        self._server = ThreadingHTTPServer((host, port), Handler)
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="usv-swarm live view", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}/"

    def iteration(self, record: RunRecord) -> None:
        with self._lock:
            self._record = record
            self._complete = (len(record.truth_rows), len(record.track_rows), len(record.assignment_rows),
                              len(record.truth_series))

    def finish(self, summary: dict) -> None:
        with self._lock:
            self._summary = summary_html(summary)
            self._lock.notify_all()

    def close(self, linger_s: float = LINGER_S) -> None:
        """Stop serving, once every page that polled has seen the finished run (or after
        `linger_s`)."""
        with self._lock:
            self._lock.wait_for(lambda: self._summary is None or all(self._clients.values()), timeout=linger_s)
        self._server.shutdown()
        self._server.server_close()
        self._thread.join()

    def _serve(self, req: BaseHTTPRequestHandler) -> None:
        url = urlsplit(req.path)
        if url.path == "/":
            self._send(req, 200, "text/html; charset=utf-8", self._page)
        elif url.path == "/frames":
            q = parse_qs(url.query)
            try:
                since = int(q.get("since", ["0"])[0])
            except ValueError:
                self._send(req, 400, "text/plain", b"since: expected a frame count")
                return
            body = self._answer(max(0, since), q.get("client", [""])[0][:64])
            self._send(req, 200, "application/json", json.dumps(body, allow_nan=False).encode())
        elif url.path == "/favicon.ico":
            self._send(req, 204, "image/x-icon", b"")
        else:
            self._send(req, 404, "text/plain", b"not found")

    @staticmethod
    def _send(req: BaseHTTPRequestHandler, status: int, kind: str, body: bytes) -> None:
        req.send_response(status)
        req.send_header("Content-Type", kind)
        req.send_header("Content-Length", str(len(body)))
        req.send_header("Cache-Control", "no-store")
        req.end_headers()
        req.wfile.write(body)

    def _answer(self, since: int, client: str) -> dict:
        with self._lock:
            self._catch_up()
            frames = self._frames[since:since + CHUNK_FRAMES]
            more = since + len(frames) < len(self._frames)
            done = self._summary is not None and not more
            if client:
                self._clients[client] = done
                self._lock.notify_all()
            body = _batch(frames, self._series_keys)
            body.update(more=more, done=done, summary=self._summary,
                        status=f"live view: finished, {len(self._frames)} iterations" if self._summary is not None
                        else f"live view: running ({self._iterations} iterations in all)")
        return body

    def _catch_up(self) -> None:
        """Turn the rows told complete since the last call into frames (lock held)."""
        r, (t0, k0, a0, i0), (t1, k1, a1, i1) = self._record, self._done_at, self._complete
        if r is None or i1 == i0:
            return
        replay = build_replay(columns(TRUTH_CSV, r.truth_rows[t0:t1]), columns(TRACKS_CSV, r.track_rows[k0:k1]),
                              columns(ASSIGNMENTS_CSV, r.assignment_rows[a0:a1]), r.radius_m, max_rows=None,
                              source="live view")
        merged = [{**t, **(r.planner_series[i] if i < len(r.planner_series) else {})}
                  for i, t in enumerate(r.truth_series[:i1])]
        keys = set(TIMESERIES).union(*merged)
        series = metric_series({k: np.array([row.get(k, math.nan) for row in merged], dtype=float) for k in keys})
        data = frames_json(replay, {k: series[k][i0:i1] for k in self._series_keys})
        for f in range(replay.frames):
            frame = {"time_s": data["time_s"][f], "series": {k: v[f] for k, v in data["series"].items()}}
            for name in ("boats", "targets", "tracks"):
                a, b = data[f"{name}_start"][f], data[f"{name}_end"][f]
                frame[name] = {k: v[a:b] for k, v in data[name].items()}
            self._frames.append(frame)
        self._done_at = self._complete


def _batch(frames: list[dict], series_keys: list[str]) -> dict:
    """Frames as the page streams them: columns, and each frame's row range in them."""
    out: dict = {"time_s": [f["time_s"] for f in frames], "series": {k: [f["series"][k] for f in frames]
                                                                     for k in series_keys}}
    for name in ("boats", "targets", "tracks"):
        cols: dict[str, list] = {}
        start, end, n = [], [], 0
        for f in frames:
            layer = f[name]
            rows = len(next(iter(layer.values()))) if layer else 0
            for k, v in layer.items():
                cols.setdefault(k, []).extend(v)
            start.append(n)
            n += rows
            end.append(n)
        out[name] = cols
        out[f"{name}_start"], out[f"{name}_end"] = start, end
    return out


def _empty_timeseries(classes) -> dict[str, np.ndarray]:
    """Timeseries columns with no rows (to learn which metric series a run will have)."""
    cols = {k: np.zeros(0) for k in TIMESERIES}
    for cls in classes:
        cols[f"link_{cls}_sent"] = cols[f"link_{cls}_delivered"] = np.zeros(0)
    return cols
