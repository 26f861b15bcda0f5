"""report.html and the live view in a real browser (headless Debian Chromium over
Playwright), the network closed but for the file and the live view's own loopback server:
the replay's frames hold the run's truth, the slider and play move the picture, the page has
no console errors; the live view shows boats moving as a run proceeds, an external-endpoints
run included."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
import urllib.request
from collections import defaultdict
from pathlib import Path

import numpy as np
import yaml

from bridge.config import from_dict
from tests.browser import chromium
from tests.integration.small import SMALL
from usv_swarm.inprocess import run_mission
from usv_swarm.mission_config import MissionConfig

ROOT = Path(__file__).resolve().parents[2]
CLI = Path(sys.executable).parent / "usv-swarm"
ALL_FRAMES_JS = """(() => {
  const A = (x) => Array.from(x);
  const f = doc.get_model_by_name("frames").data, b = doc.get_model_by_name("boats_all").data;
  const t = doc.get_model_by_name("targets_all").data, k = doc.get_model_by_name("tracks_all").data;
  const cols = (d) => Object.fromEntries(Object.entries(d).map(([c, v]) => [c, A(v)]));
  return {frames: cols(f), boats: cols(b), targets: cols(t), tracks: cols(k)};
})()"""
SHOWN_JS = """(() => {
  const b = doc.get_model_by_name("boats").data, t = doc.get_model_by_name("targets").data;
  const k = doc.get_model_by_name("slider").value;
  return {k: k, time_s: doc.get_model_by_name("frames").data.time_s[k], status: doc.get_model_by_name("status").text,
          sysid: Array.from(b.sysid),
          north_m: Array.from(b.north_m), east_m: Array.from(b.east_m), target_id: Array.from(t.id),
          target_north_m: Array.from(t.north_m), target_east_m: Array.from(t.east_m)};
})()"""


def _truth(run: Path) -> dict[float, dict[str, dict[int, tuple[float, float, float]]]]:
    """truth.csv by time, kind and id: (north, east, heading)."""
    out: dict = defaultdict(lambda: {"boat": {}, "target": {}})
    for r in csv.DictReader(open(run / "truth.csv")):
        out[float(r["time_s"])][r["kind"]][int(r["id"])] = (float(r["north_m"]), float(r["east_m"]),
                                                            float(r["heading_deg"]))
    return out


def _assert_frame_is_truth(truth_at: dict, ids, north, east, kind: str) -> None:
    want = truth_at[kind]
    assert sorted(int(i) for i in ids) == sorted(want), kind
    for i, n, e in zip(ids, north, east):
        assert abs(n - want[int(i)][0]) < 1e-3 and abs(e - want[int(i)][1]) < 1e-3, (kind, i)


def _assert_frames_hold_the_truth(data: dict, truth: dict) -> int:
    """Every frame of the page holds truth.csv's boats (position, heading) and targets at its
    time; returns how many frames were checked."""
    f = data["frames"]
    for k, t in enumerate(f["time_s"]):
        at = truth[t]
        for name, kind, id_col in (("boats", "boat", "sysid"), ("targets", "target", "id")):
            a, b = f[f"{name}_start"][k], f[f"{name}_end"][k]
            rows = {c: v[a:b] for c, v in data[name].items()}
            _assert_frame_is_truth(at, rows[id_col], rows["north_m"], rows["east_m"], kind)
        a, b = f["boats_start"][k], f["boats_end"][k]
        for s, angle in zip(data["boats"]["sysid"][a:b], data["boats"]["angle_rad"][a:b]):
            turn = (angle + np.radians(at["boat"][s][2]) + np.pi) % (2 * np.pi) - np.pi
            assert abs(turn) < 1e-3, (k, s)  # the triangle points along the heading
    return len(f["time_s"])


def test_report_replays_the_run_in_a_browser_from_disk(tmp_path):
    cfg = from_dict(MissionConfig, SMALL, source="test")
    out = tmp_path / "run"
    run_mission(cfg, out)
    report = out / "report.html"
    assert 1e6 < report.stat().st_size < 5e6
    html = report.read_text()
    assert not re.search(r"<(script|link)[^>]+(src|href)=", html)  # everything inlined
    truth = _truth(out)
    with chromium(tmp_path / "profile") as b:
        b.page.goto(report.as_uri())
        b.wait("doc.get_model_by_name('frames') !== null")
        data = b.doc(ALL_FRAMES_JS)
        assert _assert_frames_hold_the_truth(data, truth) == len(truth) == 60

        # the boats' lines end at the estimates assignments.csv says they headed for
        chosen = {(float(r["time_s"]), int(r["boat"])): (float(r["target_north_m"]), float(r["target_east_m"]))
                  for r in csv.DictReader(open(out / "assignments.csv")) if r["target_north_m"] != "nan"}
        f, boats = data["frames"], data["boats"]
        heading_for = 0
        for k, t in enumerate(f["time_s"]):
            for i in range(f["boats_start"][k], f["boats_end"][k]):
                want = chosen.get((t, boats["sysid"][i]))
                got = (boats["target_north_m"][i], boats["target_east_m"][i])
                if want is None:
                    assert all(np.isnan(got))
                else:
                    heading_for += 1
                    assert np.allclose(got, want, atol=1e-3)
        assert heading_for > 20
        tracks = list(csv.DictReader(open(out / "tracks.csv")))
        assert len(data["tracks"]["track"]) == len(tracks) > 0
        assert all(w >= h > 0 for w, h in zip(data["tracks"]["width_m"], data["tracks"]["height_m"]))

        # dragging the slider shows another frame: its truth, and a different picture
        canvas = b.page.locator("canvas").first
        before = canvas.screenshot()
        assert b.doc(SHOWN_JS)["k"] == 0
        handle, bar = b.page.locator(".noUi-handle"), b.page.locator(".noUi-base").bounding_box()
        hb = handle.bounding_box()
        b.page.mouse.move(hb["x"] + hb["width"] / 2, hb["y"] + hb["height"] / 2)
        b.page.mouse.down()
        b.page.mouse.move(bar["x"] + 0.6 * bar["width"], hb["y"] + hb["height"] / 2, steps=8)
        b.page.mouse.up()
        shown = b.doc(SHOWN_JS)
        assert 20 < shown["k"] < 50
        at = truth[shown["time_s"]]
        _assert_frame_is_truth(at, shown["sysid"], shown["north_m"], shown["east_m"], "boat")
        _assert_frame_is_truth(at, shown["target_id"], shown["target_north_m"], shown["target_east_m"], "target")
        b.page.wait_for_timeout(100)  # let the canvas repaint before grabbing it
        assert canvas.screenshot() != before

        # play advances the frames; pause stops them
        b.page.get_by_role("button", name="play").click()
        b.wait(f"doc.get_model_by_name('slider').value >= {shown['k'] + 3}")
        b.page.get_by_role("button", name="pause").click()
        stopped = b.doc("doc.get_model_by_name('slider').value")
        b.page.wait_for_timeout(400)
        assert b.doc("doc.get_model_by_name('slider').value") == stopped
        b.page.screenshot(path=str(tmp_path / "report.png"), full_page=True)
        assert b.errors == [] and b.blocked == []
    assert (tmp_path / "report.png").stat().st_size > 50_000


def _live_url(proc: subprocess.Popen) -> str:
    line = proc.stdout.readline()
    found = re.search(r"live view at (http://127\.0\.0\.1:\d+/)", line)
    assert found, line
    return found.group(1)


def test_the_live_view_shows_real_boats_moving_as_an_external_endpoints_run_goes(tmp_path):
    sitl = subprocess.Popen([str(CLI), "sitl", "--count", "3", "--base-port", "0"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        urls = [sitl.stdout.readline().split("mavlink=")[1].strip() for _ in range(3)]
        scenario = yaml.safe_load((ROOT / "configs" / "external_endpoints.yaml").read_text())
        scenario["external"] = [{"url": u, "sysid": i + 1, "radius_m": 60, "max_speed_mps": 2.0}
                                for i, u in enumerate(urls)]
        scenario.update(duration_s=30, ready_timeout_s=20)  # real time: long enough to load the page on a busy machine
        scenario["world"].update(target_count=1, targets=[{"motion": "static", "north_m": 30, "east_m": 10}])
        path = tmp_path / "ext.yaml"
        path.write_text(yaml.safe_dump(scenario))
        out = tmp_path / "ext"
        run = subprocess.Popen([str(CLI), "run", str(path), "--out", str(out), "--view", "--quiet"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            url = _live_url(run)
            origin = url.rstrip("/")
            with chromium(tmp_path / "profile", allow=(origin,)) as b:
                b.page.goto(url)
                b.wait("doc.get_model_by_name('frames').data.time_s.length >= 2", 90_000)
                first = b.doc(SHOWN_JS)
                for frames in range(5, 16):  # a boat slowing near the target takes a few more frames to cover 1 m
                    b.wait(f"doc.get_model_by_name('frames').data.time_s.length >= {first['k'] + frames}")
                    later = b.doc(SHOWN_JS)
                    moved = np.hypot(np.subtract(later["north_m"], first["north_m"]),
                                     np.subtract(later["east_m"], first["east_m"]))
                    if np.all(moved > 1.0):
                        break
                assert later["k"] >= first["k"] + 4 and later["time_s"] > first["time_s"]  # it follows the run
                assert "running" in later["status"]
                assert first["sysid"] == later["sysid"] == [1, 2, 3]
                assert np.all(moved > 1.0), moved  # the boats move on the page as they move for real
                assert len(later["target_id"]) == 2  # the virtual targets are there too
                b.wait("doc.get_model_by_name('tracks').data.track.length > 0")  # and the tracks of them
                b.wait("doc.get_model_by_name('status').text.includes('finished')", 90_000)
                b.wait("doc.get_model_by_name('summary').text.includes('usv-summary')")
                b.page.screenshot(path=str(tmp_path / "live.png"), full_page=True)
                data = b.doc(ALL_FRAMES_JS)
                assert b.errors == [] and b.blocked == []
            assert run.wait(timeout=60) == 0, run.stderr.read()
        finally:
            run.kill()
            run.communicate(timeout=30)
    finally:
        sitl.terminate()
        sitl.communicate(timeout=30)
    truth = _truth(out)
    assert _assert_frames_hold_the_truth(data, truth) == len(truth) >= 28  # every iteration, as recorded
    assert len(data["tracks"]["track"]) == len(list(csv.DictReader(open(out / "tracks.csv")))) > 0
    assert (tmp_path / "live.png").stat().st_size > 50_000


def test_the_live_view_follows_a_processes_run(tmp_path):
    from usv_swarm.live import LiveView
    from usv_swarm.processes import run_processes

    cfg = from_dict(MissionConfig, {**SMALL, "duration_s": 10}, source="test")
    view = LiveView(cfg)
    try:
        run_processes(cfg, tmp_path / "p", figures=False, observer=view)
        with urllib.request.urlopen(f"{view.url}frames?since=0&client=test", timeout=30) as r:
            body = json.loads(r.read())
    finally:
        view.close()
    assert body["done"] and not body["more"] and "usv-summary" in body["summary"]
    data = {"frames": {k: body[k] for k in ("time_s", "boats_start", "boats_end", "targets_start", "targets_end")},
            "boats": body["boats"], "targets": body["targets"]}
    truth = _truth(tmp_path / "p")
    assert _assert_frames_hold_the_truth(data, truth) == len(truth) == 10
    assert len(body["series"]["coverage"]) == 10 and body["series"]["coverage"][-1] > 0


def test_the_live_view_refuses_bad_requests_and_keeps_serving():
    import urllib.error

    from usv_swarm.live import LiveView

    view = LiveView(from_dict(MissionConfig, SMALL, source="test"))
    try:
        for path, status in (("frames?since=soon", 400), ("nothing/here", 404), ("favicon.ico", 204)):
            try:
                with urllib.request.urlopen(view.url + path, timeout=30) as r:
                    got = r.status
            except urllib.error.HTTPError as exc:
                got = exc.code
            assert got == status, path
        with urllib.request.urlopen(f"{view.url}frames?since=-5", timeout=30) as r:
            body = json.loads(r.read())
        assert body["time_s"] == [] and not body["done"] and body["status"] == "live view: running (60 iterations in all)"
        with urllib.request.urlopen(view.url, timeout=30) as r:
            assert b"small seed 4: usv-swarm run (live)" in r.read()
    finally:
        view.close()
