"""report.html: a run you can watch, in one self-contained file that opens from disk with no
network and no server. A Bokeh document with its JavaScript inlined (`bokeh.resources.INLINE`):
the replay (boats as triangles pointing along their heading, sensing discs, true targets,
confirmed tracks with 2-sigma ellipses, dashed lines from each boat to the target estimate it
heads for) with a time slider and play/pause, the metric plots over time with a marker at the
replay's time, and the summary table.

Bokeh rather than Plotly: its standalone bundle for these models is about 1.7 MB where
Plotly's is 4.6 MB, which would leave almost nothing of a 5 MB page for the data; and it has
the glyphs a replay needs in data units (ellipses, discs) and widgets driven by small CustomJS
callbacks. Frames live in flat columns grouped by frame (`usv_swarm.replay`); a frame is
shown by slicing them into the plotted sources, in the browser.

The live view (`usv_swarm.live`) serves the same page built with no frames and a poller that
streams frames into it as the run goes.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from bokeh.document import Document
from bokeh.embed import file_html
from bokeh.layouts import column, gridplot, row
from bokeh.models import (
    ColumnDataSource,
    CustomJS,
    Div,
    HoverTool,
    Legend,
    Range1d,
    Select,
    Slider,
    Span,
    Toggle,
)
from bokeh.plotting import figure
from bokeh.resources import INLINE

from bridge.area import AreaConfig
from bridge.recording import write_atomic
from usv_swarm.replay import PICTURE_CENTRAL, SERIES, Layer, Replay

PLAYBACK_FPS = ("1", "2", "5", "10", "20", "50")  # frames per second of play
LIVE_POLL_MS = 2000  # the live page asks for new frames every 2 s (each answer repaints the map)
LIVE_SERIES_MS = 10_000  # and draws the metric plots' new rows every 10 s (a repaint of six plots)

# Shows frame `slider.value`: each layer's rows of that frame sliced into its plotted source
# (tracks only of the chosen picture), the time in the slider's title, and the metric plots'
# time markers. Nothing here changes a Div: a Div's new text makes Bokeh lay out and repaint
# the whole page (~150 ms), the slider's title and the markers cost a few ms. Moving the
# markers repaints the six metric plots; the live page leaves them off while it follows.
SHOW_FRAME_JS = """
const n = frames.data.time_s.length;
const k = Math.max(0, Math.min(slider.value, n - 1));
const pick = picture.value === "all" ? null : Number(picture.value);
function cut(all, view, name, keep) {
  const out = {};
  if (n === 0) { for (const c of Object.keys(all.data)) out[c] = []; view.data = out; return; }
  const a = frames.data[name + "_start"][k], b = frames.data[name + "_end"][k];
  let rows = null;
  if (keep !== null) { rows = []; for (let i = a; i < b; i++) if (keep(i)) rows.push(i); }
  for (const c of Object.keys(all.data)) {
    const col = all.data[c];
    out[c] = rows === null ? col.slice(a, b) : rows.map((i) => col[i]);
  }
  view.data = out;
}
cut(boats_all, boats, "boats", null);
cut(targets_all, targets, "targets", null);
cut(tracks_all, tracks, "tracks", pick === null ? null : (i) => tracks_all.data.picture[i] === pick);
const t = n ? frames.data.time_s[k] : NaN;
slider.title = n ? `t = ${t.toFixed(1)} s, frame ${k + 1} of ${n}` : "waiting for the first frame";
const mark = n > 0 && !(live && k === n - 1);  // live, at the newest frame: the plots' right edge anyway
for (const s of spans) s.location = mark ? t : null;
"""

# Play/pause: step the slider a frame at a time at the chosen rate; at the end stop (a
# recorded run) or wait for more frames (live).
PLAY_JS = """
const st = window.usv_play || (window.usv_play = {});
clearTimeout(st.timer);
toggle.label = toggle.active ? "pause" : "play";
if (!toggle.active) return;
const last = () => frames.data.time_s.length - 1;
if (!live && slider.value >= last()) slider.value = 0;
function tick() {
  if (!toggle.active) return;
  if (slider.value < last()) slider.value = slider.value + 1;
  else if (!live) { toggle.active = false; return; }
  st.timer = setTimeout(tick, 1000 / Number(speed.value));
}
st.timer = setTimeout(tick, 1000 / Number(speed.value));
"""

# The live page: poll the server for frames after those it holds, stream them in, follow the
# newest frame while the slider is at the end, draw the metric rows every `series_ms`, stop
# once the run has finished.
LIVE_JS = """
const st = window.usv_live || (window.usv_live = {n: 0, client: Math.random().toString(36).slice(2), pending: {},
                                                   drawn: -Infinity});
const nan = (v) => (v === null ? NaN : v);
function add(src, cols) {
  const out = {};
  for (const [c, v] of Object.entries(cols)) out[c] = v.map(nan);
  src.stream(out);
}
async function poll() {
  let wait = interval_ms;
  try {
    const r = await fetch(`frames?since=${st.n}&client=${st.client}`, {cache: "no-store"});
    const b = await r.json();
    const m = b.time_s.length;
    if (m) {
      const follow = slider.value >= st.n - 1;
      const base = {boats: boats_all.data.sysid.length, targets: targets_all.data.id.length,
                    tracks: tracks_all.data.picture.length};
      add(boats_all, b.boats);
      add(targets_all, b.targets);
      add(tracks_all, b.tracks);
      for (const [c, v] of Object.entries(b.series)) (st.pending[c] = st.pending[c] || []).push(...v);
      const f = {time_s: b.time_s};
      for (const name of ["boats", "targets", "tracks"]) {
        f[name + "_start"] = b[name + "_start"].map((x) => x + base[name]);
        f[name + "_end"] = b[name + "_end"].map((x) => x + base[name]);
      }
      frames.stream(f);
      st.n += m;
      slider.end = Math.max(1, st.n - 1);
      if (follow && slider.value === st.n - 1) show.execute(slider);  // a first frame at 0: no change event
      else if (follow) slider.value = st.n - 1;
    }
    if (status.text !== b.status) status.text = b.status;  // only on a change: a Div's text lays out the page
    const now = performance.now();
    if (st.pending.time_s && st.pending.time_s.length && ((b.done && !b.more) || now - st.drawn >= series_ms)) {
      add(series, st.pending);  // the six metric plots repaint: every few seconds, not every poll
      st.pending = {};
      st.drawn = now;
    }
    if (b.summary && summary.text !== b.summary) summary.text = b.summary;
    if (b.more) wait = 0;
    else if (b.done) return;
  } catch (e) {
    status.text = "live view: the run cannot be reached (finished or stopped)";
    return;
  }
  setTimeout(poll, wait);
}
poll();
"""


@dataclass(frozen=True)
class PageInfo:
    """What the page shows besides the frames: title, area, the pictures one can pick
    (PICTURE_CENTRAL or boats' sysids) and the link classes with delivery series."""

    title: str
    area: AreaConfig
    pictures: tuple[int, ...]
    delivery: tuple[str, ...]  # "dataplane", then emulated link classes


def _frames_source(replay: Replay) -> ColumnDataSource:
    data = {"time_s": np.asarray(replay.time_s, dtype=np.float64)}
    for name in ("boats", "targets", "tracks"):
        start = getattr(replay, name).start
        data[f"{name}_start"] = start[:-1].astype(np.int32)
        data[f"{name}_end"] = start[1:].astype(np.int32)
    return ColumnDataSource(data, name="frames")


def _sources(layer: Layer, name: str, first: bool) -> tuple[ColumnDataSource, ColumnDataSource]:
    """All rows of a layer (not drawn) and the plotted source (frame 0's rows, if any)."""
    shown = layer.frame(0) if first else {k: v[:0] for k, v in layer.data.items()}
    return ColumnDataSource(dict(layer.data), name=f"{name}_all"), ColumnDataSource(shown, name=name)


def _map(info: PageInfo, boats, targets, tracks) -> figure:
    a = info.area
    pad = 0.04 * max(a.north_max_m - a.north_min_m, a.east_max_m - a.east_min_m)
    p = figure(title="replay", width=600, height=600, match_aspect=True, x_axis_label="east (m)",
               y_axis_label="north (m)", tools="pan,wheel_zoom,box_zoom,reset,save",
               x_range=Range1d(a.east_min_m - pad, a.east_max_m + pad),
               y_range=Range1d(a.north_min_m - pad, a.north_max_m + pad), name="map")
    p.quad(left=a.east_min_m, right=a.east_max_m, bottom=a.north_min_m, top=a.north_max_m,
           fill_alpha=0, line_color="grey", line_dash="dotted")
    discs = p.circle(x="east_m", y="north_m", radius="radius_m", source=boats, fill_color="steelblue",
                     fill_alpha=0.07, line_color="steelblue", line_alpha=0.35)
    lines = p.segment(x0="east_m", y0="north_m", x1="target_east_m", y1="target_north_m", source=boats,
                      line_color="darkorange", line_dash="dashed", line_width=1.2)
    ellipses = p.ellipse(x="east_m", y="north_m", width="width_m", height="height_m", angle="angle_rad",
                         source=tracks, fill_color="seagreen", fill_alpha=0.15, line_color="seagreen")
    centres = p.scatter(x="east_m", y="north_m", source=tracks, marker="circle", size=4, color="seagreen")
    truth = p.scatter(x="east_m", y="north_m", source=targets, marker="x", size=12, line_width=2.5, color="red")
    hulls = p.scatter(x="east_m", y="north_m", source=boats, marker="triangle", angle="angle_rad", size=13,
                      fill_color="navy", line_color="white")
    p.add_tools(HoverTool(renderers=[hulls], tooltips=[("boat", "@sysid"), ("north, east", "@north_m{0.0}, @east_m{0.0} m")]),
                HoverTool(renderers=[centres], tooltips=[("track", "@track"), ("picture", "@picture")]),
                HoverTool(renderers=[truth], tooltips=[("target", "@id")]))
    p.add_layout(Legend(items=[("boat", [hulls]), ("sensing disc", [discs]), ("true target", [truth]),
                               ("track, 2-sigma", [ellipses, centres]), ("heads for", [lines])],
                        location="top_left", background_fill_alpha=0.7, label_text_font_size="8pt"))
    return p


def _metric_plots(series: ColumnDataSource, info: PageInfo) -> tuple[list, list[Span]]:
    plots, spans = [], []
    x_range = None
    specs = [(k, title, unit) for k, title, unit in SERIES] + [("delivery", "delivery so far", "delivered / sent")]
    for key, title, unit in specs:
        p = figure(title=title, width=330, height=190, x_axis_label="time (s)", y_axis_label=unit,
                   tools="pan,xwheel_zoom,box_zoom,reset", name=f"plot_{key}",
                   **({"x_range": x_range} if x_range is not None else {}))
        x_range = p.x_range
        if key == "delivery":
            p.y_range = Range1d(0.0, 1.05)
            palette = ("black", "steelblue", "darkorange", "seagreen", "crimson", "purple")
            for n, cls in enumerate(info.delivery):
                p.line("time_s", f"delivery_{cls}", source=series, color=palette[n % len(palette)], legend_label=cls)
            p.legend.label_text_font_size = "7pt"
            p.legend.location = "bottom_left"
        else:
            p.line("time_s", key, source=series, line_width=1.5)
        span = Span(location=None, dimension="height", line_color="crimson", line_width=1)
        p.add_layout(span)
        spans.append(span)
        plots.append(p)
    return plots, spans


def summary_html(summary: dict) -> str:
    """The summary table: the run's identity, its metrics, message counts, link totals and
    wall time, one row per value."""
    rows = [("run", f"{summary.get('name')} seed {summary.get('seed')}, {summary.get('mode')}"),
            ("sim time", f"{summary.get('sim_time_s', 0):.1f} s, {summary.get('iterations')} iterations"
             + (" (interrupted)" if summary.get("interrupted") else "")),
            ("boats, targets", f"{len(summary.get('boats', []))}, {summary.get('targets')}")]
    for key, value in summary.get("metrics", {}).items():
        if isinstance(value, dict):
            value = f"{len(value)} targets" if key == "first_track_s" else value
        rows.append((key, _fmt(value)))
    rows += [(f"messages: {k}", _fmt(v)) for k, v in summary.get("messages", {}).items()]
    for cls, totals in summary.get("links", {}).items():
        rows.append((f"link {cls}", ", ".join(f"{k} {_fmt(v)}" for k, v in totals.items())))
    if "wall" in summary:
        rows.append(("wall time", f"{summary['wall']['seconds']:.1f} s ({summary['wall']['realtime_factor']:g}x real time)"))
    body = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>" for k, v in rows)
    return ('<table style="border-collapse:collapse;font:12px sans-serif" class="usv-summary">'
            '<caption style="text-align:left;font-weight:bold">summary</caption>' + body + "</table>")


def _fmt(value) -> str:
    if isinstance(value, float):
        return "n/a" if math.isnan(value) else f"{value:.4g}"
    return "n/a" if value is None else str(value)


def build_page(replay: Replay, series: dict[str, np.ndarray], info: PageInfo, summary: str,
               live: bool = False) -> str:
    """The page as HTML text: `replay`'s frames, the metric `series` (`replay.metric_series`
    columns), `summary` (HTML). `live`: the page polls its server for further frames."""
    frames = _frames_source(replay)
    boats_all, boats = _sources(replay.boats, "boats", replay.frames > 0)
    targets_all, targets = _sources(replay.targets, "targets", replay.frames > 0)
    tracks_all, tracks = _sources(replay.tracks, "tracks", replay.frames > 0)
    series_src = ColumnDataSource({k: np.asarray(v, dtype=np.float64) for k, v in series.items()}, name="series")
    last = max(1, replay.frames - 1)
    slider = Slider(start=0, end=last, value=0, step=1, show_value=False, width=600, name="slider")
    toggle = Toggle(label="play", active=False, width=90, name="play")
    speed = Select(title="frames per second", value="10", options=list(PLAYBACK_FPS), width=130, name="speed")
    options = [("all", "all pictures")] + [(str(p), "central picture" if p == PICTURE_CENTRAL else f"boat {p}'s picture")
                                           for p in info.pictures]
    picture = Select(title="tracks of", value="all", options=options, width=170, name="picture")
    status = Div(text="" if not live else "live view: connecting", width=600, name="status")
    summary_div = Div(text=summary, width=680, name="summary")
    plots, spans = _metric_plots(series_src, info)
    show = CustomJS(args=dict(frames=frames, slider=slider, picture=picture, spans=spans, live=live,
                              boats_all=boats_all, boats=boats, targets_all=targets_all, targets=targets,
                              tracks_all=tracks_all, tracks=tracks), code=SHOW_FRAME_JS)
    slider.js_on_change("value", show)
    picture.js_on_change("value", show)
    toggle.js_on_change("active", CustomJS(args=dict(toggle=toggle, slider=slider, speed=speed, frames=frames,
                                                     live=live), code=PLAY_JS))
    slider.title = (f"t = {replay.time_s[0]:.1f} s, frame 1 of {replay.frames}" if replay.frames
                    else "waiting for the first frame")
    for s in spans:
        s.location = float(replay.time_s[0]) if replay.frames else None
    m = _map(info, boats, targets, tracks)
    doc = Document()
    doc.add_root(column(
        Div(text=f"<h2 style='margin:4px 0'>{html.escape(info.title)}</h2>"),
        row(column(m, row(toggle, speed, picture), slider, status),
            column(gridplot(plots, ncols=2, toolbar_location="right"), summary_div))))
    if live:
        doc.js_on_event("document_ready", CustomJS(args=dict(
            frames=frames, slider=slider, show=show, status=status, summary=summary_div, series=series_src,
            boats_all=boats_all, targets_all=targets_all, tracks_all=tracks_all, interval_ms=LIVE_POLL_MS,
            series_ms=LIVE_SERIES_MS),
            code=LIVE_JS))
    return file_html(doc, resources=INLINE, title=info.title)


def page_info(name: str, seed: int, mode: str, sysids: list[int], area: AreaConfig, series: dict) -> PageInfo:
    """The page's `PageInfo`: the central picture or each boat's, and the delivery series
    that `series` holds."""
    delivery = tuple(k[len("delivery_"):] for k in series if k.startswith("delivery_"))
    return PageInfo(f"{name} seed {seed}: usv-swarm run", area,
                    (PICTURE_CENTRAL,) if mode == "central" else tuple(sysids), delivery)


def write_report(run: Path, replay: Replay, series: dict[str, np.ndarray], info: PageInfo, summary: dict) -> Path:
    """report.html of a run directory, written atomically; returns its path."""
    path = Path(run) / "report.html"
    write_atomic(path, build_page(replay, series, info, summary_html(summary)))
    return path


def frames_json(replay: Replay, series: dict[str, np.ndarray], decimals: int = 3) -> dict:
    """A replay's frames as the live page streams them: columns as lists (NaN as null,
    positions rounded to millimetres), each frame's row range relative to this batch."""
    def col(a):
        a = np.asarray(a)
        if a.dtype.kind == "f":
            a = np.round(a.astype(np.float64), decimals)
            return [None if not math.isfinite(v) else v for v in a.tolist()]
        return a.tolist()

    out = {"time_s": col(replay.time_s), "series": {k: col(v) for k, v in series.items()}}
    for name in ("boats", "targets", "tracks"):
        layer = getattr(replay, name)
        out[name] = {k: col(v) for k, v in layer.data.items()}
        out[f"{name}_start"] = layer.start[:-1].tolist()
        out[f"{name}_end"] = layer.start[1:].tolist()
    return out

