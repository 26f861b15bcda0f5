"""Hostile-input soak against a live `usv-swarm sitl` (issue 14's corpus, run for a set time).

Starts `usv-swarm sitl --scenario sitl_world` (5 boats, Zenoh data plane with its default
user/password and access control) and, for `--duration-s`, cycles through:
- garbage bytes on boat 1's MAVLink port (random bytes with false MAVLink 1/2 start markers);
- frames with a valid CRC and absurd fields (every numeric field drawn from its type's
  extremes, NaN, +-inf, 1e38 for floats) of the messages a boat handles, on boat 1's port;
- PARAM_SET of every bounded parameter at its extremes and beyond (and NaN, +-inf), on boat 3;
- data-plane payloads: a session holding boat 1's credentials publishes garbage, truncated
  and absurd samples on its own keys and forged ones on boat 2's and the clock keys, while a
  consumer session (the station's credentials) decodes everything it receives;
- scenario files: random mutations of a packaged scenario, alias bombs, deep nesting and
  binary garbage through the scenario loader (in this process).
Meanwhile two bystander GCS connections (boats 2 and 4) and one on the attacked boat 1 time
every HEARTBEAT. Reported as JSON: inputs tried per kind, crashes (the sitl process dying,
boats stopped by a contained failure, loader errors that are not a clean ConfigError), the
largest heartbeat gap per watched boat, the consumer's rejections, and the sitl's memory
(RSS at the start, the end and the peak).

    python benchmarks/soak_hostile.py [--duration-s 60] [--seed 1]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import select
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.params import PARAM_BOUNDS
from bridge.clock import Stopwatch
from bridge.config import ConfigError, from_dict, load_yaml_mapping
from bridge.dataplane import DataPlane
from bridge.payload import ENVELOPE, SCHEMA_VERSION
from bridge.zenoh_pubsub import ZenohConfig, open_zenoh
from bridge.zenoh_security import STATION, boat_identity, read_credentials
from usv_swarm.mission_config import MissionConfig
from usv_swarm.scenario_library import resolve

CLI = Path(sys.executable).parent / "usv-swarm"
ATTACKED = ("COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT",
            "PARAM_SET", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "MISSION_COUNT", "MISSION_ITEM_INT",
            "MISSION_REQUEST_INT", "MISSION_REQUEST_LIST", "MISSION_SET_CURRENT", "MISSION_CLEAR_ALL", "SET_MODE",
            "REQUEST_DATA_STREAM", "FILE_TRANSFER_PROTOCOL", "SETUP_SIGNING", "HEARTBEAT", "COMMAND_ACK")
INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
              "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-2**63, 2**63 - 1),
              "uint64_t": (0, 2**64 - 1)}
FLOATS = (0.0, -1.0, 1e38, -1e38, math.nan, math.inf, -math.inf, 3.4e38)


def start_sitl(work: Path) -> tuple[subprocess.Popen, list[str], str, str, str]:
    """The sitl process, its boats' MAVLink URLs, its router, fleet and credentials file."""
    proc = subprocess.Popen([str(CLI), "sitl", "--scenario", "sitl_world", "--base-port", "0"], cwd=work,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    urls, plane = [], None
    for line in proc.stdout:
        if m := re.match(r"boat sysid=\d+ mavlink=(tcp:\S+)", line):
            urls.append(m.group(1))
        if m := re.match(r"data plane: zenoh (\S+) fleet=(\S+); user/password from (\S+?),", line):
            plane = m.groups()
            break
    if plane is None:
        raise SystemExit(f"soak: the sitl did not announce its data plane ({urls})")
    threading.Thread(target=proc.stdout.read, daemon=True).start()  # keep draining its output
    return proc, urls, *plane


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return math.nan


class Watch(threading.Thread):
    """A GCS on one boat's port: the largest gap between its heartbeats, its STATUSTEXTs."""

    def __init__(self, url: str, stop: threading.Event) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(url, source_system=254, source_component=190)
        self.stop, self.gap_s, self.errors = stop, 0.0, 0
        self.last: float | None = None
        self.heard = threading.Event()  # set at the first heartbeat

    def run(self) -> None:
        while not self.stop.is_set():
            self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            msg = self.conn.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=0.5)
            now = time.monotonic()
            if msg is not None and msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                if self.last is not None:
                    self.gap_s = max(self.gap_s, now - self.last)
                self.last = now
                self.heard.set()
            elif msg is not None and msg.get_type() == "STATUSTEXT" and "Internal Error" in msg.text:
                self.errors += 1
        if self.last is not None:
            self.gap_s = max(self.gap_s, time.monotonic() - self.last)


def _field(rng, ftype: str, length: int):
    if ftype == "char":
        return bytes(rng.integers(0, 256, max(length, 1), dtype=np.uint8))
    if ftype in ("float", "double"):
        vals = [float(rng.choice(FLOATS)) if rng.random() < 0.7 else float(rng.normal(0, 1e6))
                for _ in range(max(length, 1))]
    else:
        lo, hi = INT_RANGES[ftype]
        picks = (lo, hi, 0, 1, -1 if lo < 0 else hi - 1)  # Python ints: numpy would round 2**64 - 1
        vals = [picks[int(rng.integers(len(picks)))] if rng.random() < 0.7
                else int(rng.integers(max(lo, -2**62), min(hi, 2**62))) for _ in range(max(length, 1))]
    return vals if length else vals[0]


def absurd_frame(rng, mav, sysid: int) -> bytes:
    """A frame of a handled message with a valid CRC and absurd fields (addressed to `sysid`
    most of the time, so it is not just ignored)."""
    name = str(rng.choice(ATTACKED))
    cls = getattr(M, f"MAVLink_{name.lower()}_message")
    args = []  # fieldtypes follow fieldnames; array_lengths follow the wire order
    lengths = [cls.array_lengths[cls.ordered_fieldnames.index(f)] for f in cls.fieldnames]
    for fname, ftype, length in zip(cls.fieldnames, cls.fieldtypes, lengths):
        value = _field(rng, ftype, length)
        if fname == "target_system" and rng.random() < 0.8:
            value = sysid
        args.append(value)
    return cls(*args).pack(mav)


def garbage(rng) -> bytes:
    data = bytearray(rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8))
    for _ in range(int(rng.integers(0, 6))):  # false start markers with plausible lengths
        data.insert(int(rng.integers(0, len(data) + 1)), int(rng.choice([0xFD, 0xFE])))
    return bytes(data)


def param_extremes(mav, sysid: int) -> list[bytes]:
    frames = []
    for name, (b, _alias) in PARAM_BOUNDS.items():
        lo, hi = b.min_value, b.max_value
        for v in (lo, hi, lo - 1, hi + 1, lo * 10 - 1e6, hi * 10 + 1e6, math.nan, math.inf, -math.inf):
            frames.append(M.MAVLink_param_set_message(sysid, 1, name.encode(), float(v), 9).pack(mav))
    return frames


def hostile_samples(rng, fleet: str) -> list[tuple[str, bytes]]:
    """(key, payload): garbage, truncations and absurd values on boat 1's keys; forgeries of
    boat 2's and of the clock keys (the router's access control refuses those)."""
    out = []
    for kind, stream in enumerate(("state", "detections", "tracks"), start=1):
        seq = int(rng.integers(0, 2**32))
        head = ENVELOPE.pack(SCHEMA_VERSION, kind, 1, seq, int(rng.integers(-2**62, 2**62)))  # a valid envelope
        out.append((f"usv/{fleet}/1/{stream}", bytes(rng.integers(0, 256, int(rng.integers(0, 400)), dtype=np.uint8))))
        out.append((f"usv/{fleet}/1/{stream}", head + bytes(rng.integers(0, 256, int(rng.integers(0, 200)),
                                                                          dtype=np.uint8))))
        out.append((f"usv/{fleet}/1/{stream}", head + np.full(20, rng.choice(FLOATS)).tobytes()))
        out.append((f"usv/{fleet}/2/{stream}", head))
    out.append((f"usv/{fleet}/clock/go", b'{"k": "x", "now_us": 1e300}'))
    return out


def hostile_scenarios(rng, base: dict, tmp: Path) -> list[Path]:
    files = []
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefg", "bcdefgh"))
    deep = "name: " + "[" * 5000 + "]" * 5000
    mutated = json.loads(json.dumps(base))
    key = str(rng.choice(sorted(mutated)))
    choices = [None, -1, 1e308, "x" * 10_000, [], {"z": 1}, True]
    mutated[key] = choices[int(rng.integers(len(choices)))]
    for i, body in enumerate((bomb, deep, yaml.safe_dump(mutated),
                              bytes(rng.integers(0, 256, 2000, dtype=np.uint8)))):
        f = tmp / f"hostile{i}.yaml"
        f.write_bytes(body if isinstance(body, bytes) else body.encode())
        files.append(f)
    return files


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    with tempfile.TemporaryDirectory(prefix="soak-") as tmpdir:
        tmp = Path(tmpdir)
        proc, urls, router, fleet, creds_file = start_sitl(tmp)
        try:
            soak(args, rng, tmp, proc, urls, router, fleet, creds_file)
        finally:  # whatever happened here, the sitl does not outlive the soak
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


def soak(args, rng, tmp: Path, proc: subprocess.Popen, urls: list[str], router: str, fleet: str,
         creds_file: str) -> None:
    """Throw the corpus at the running sitl for `args.duration_s` and print the report."""
    stop = threading.Event()
    watches = {s: Watch(urls[s - 1], stop) for s in (1, 2, 4)}
    for w in watches.values():
        w.start()
    creds = read_credentials(creds_file)
    zcfg = ZenohConfig(connect=(router,))
    attacker = open_zenoh(zcfg, identity=boat_identity(1), credentials=creds)
    consumer = DataPlane(open_zenoh(zcfg, identity=STATION, credentials=creds), fleet)
    subs = [consumer.subscribe(s) for s in ("state", "detections", "tracks")]
    pubs: dict[str, object] = {}
    host, port = urls[0][4:].rsplit(":", 1)
    raw = socket.create_connection((host, int(port)), timeout=5)
    host3, port3 = urls[2][4:].rsplit(":", 1)
    raw3 = socket.create_connection((host3, int(port3)), timeout=5)
    for s in (raw, raw3):
        s.setblocking(False)
    mav = M.MAVLink(None, srcSystem=77, srcComponent=1)
    base = load_yaml_mapping(resolve("quickstart"))
    tried = dict.fromkeys(("garbage_bytes", "absurd_frames", "param_extremes", "dataplane_samples",
                           "scenario_files"), 0)
    loader_crashes: list[str] = []
    for w in watches.values():  # the watchers' first heartbeats: gaps are timed from there
        if not w.heard.wait(timeout=20):
            raise SystemExit("soak: a watched boat never sent a heartbeat")
    rss0, rss_max = rss_mb(proc.pid), 0.0
    watch = Stopwatch()
    extremes = param_extremes(mav, 3)
    while watch.elapsed_s < args.duration_s and proc.poll() is None:
        for _ in range(50):
            try:
                raw.send(garbage(rng))
                tried["garbage_bytes"] += 1
                raw.send(absurd_frame(rng, mav, 1))
                tried["absurd_frames"] += 1
            except BlockingIOError:  # the boat reads at its own pace: wait until it has
                select.select([], [raw], [], 0.01)
            except OSError:
                break
        for frame in extremes[tried["param_extremes"] % len(extremes):][:20]:
            try:
                raw3.send(frame)
                tried["param_extremes"] += 1
            except BlockingIOError:
                break
        for key, payload in hostile_samples(rng, fleet):
            pub = pubs.get(key) or pubs.setdefault(key, attacker.publisher(key))
            pub.put(payload)
            tried["dataplane_samples"] += 1
        for sub in subs:
            sub.poll()
        if tried["scenario_files"] < 4000:
            for f in hostile_scenarios(rng, base, tmp):
                try:
                    from_dict(MissionConfig, load_yaml_mapping(f), source=str(f))
                except (ConfigError, ValueError):
                    pass
                except Exception as exc:  # what the loader must never do
                    loader_crashes.append(f"{type(exc).__name__}: {exc}"[:200])
                tried["scenario_files"] += 1
        for s in (raw, raw3):  # drain the boats' replies
            try:
                while s.recv(65536):
                    pass
            except (BlockingIOError, OSError):
                pass
        rss_max = max(rss_max, rss_mb(proc.pid))
    alive = proc.poll() is None
    rss1 = rss_mb(proc.pid) if alive else math.nan
    stop.set()
    for w in watches.values():
        w.join(timeout=5)
    counters = consumer.snapshot()
    report = {
        "duration_s": round(watch.elapsed_s, 1), "inputs": tried,
        "crashes": {"sitl_exited": None if alive else proc.returncode,
                    "boats_stopped_by_internal_error": sum(w.errors for w in watches.values()),
                    "loader_crashes": len(loader_crashes), "loader_examples": loader_crashes[:3]},
        "heartbeat_gap_max_s": {f"boat{s}": round(w.gap_s, 3) for s, w in watches.items()},
        "consumer": {k: {"received": c["received"], "rejected": c["rejected"]} for k, c in counters.items()},
        "rss_mb": {"start": round(rss0, 1), "end": round(rss1, 1), "max": round(rss_max, 1),
                   "growth": round(rss1 - rss0, 1)},
    }
    print(json.dumps(report, indent=1), flush=True)
    attacker.close()
    consumer.close()


if __name__ == "__main__":
    main()
