"""Third-party MAVLink clients from PyPI against `usv-swarm sitl`, each in its own process.

MAVProxy is scripted through its stdin (no terminal); MAVSDK-Python (gRPC, with its bundled
mavsdk_server) runs a small async script. A pymavlink observer on the same TCP port checks
what the boat did: the simulator serves several clients per port.
"""

from __future__ import annotations

import os
import re
import select
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from tests.interop.sitl_process import BIN, read_until, start_sitl, wait_for
from tests.mavclient import MavClient


@pytest.fixture
def sitl(tmp_path):
    sitl = start_sitl(2, tmp_path)
    yield sitl.ports
    sitl.stop()


def test_mavproxy_connects_sets_guided_and_arms(sitl, tmp_path):
    observer = MavClient.tcp(sitl[0], sysid=250)
    proc = subprocess.Popen(
        [str(BIN / "mavproxy.py"), f"--master=tcp:127.0.0.1:{sitl[0]}", "--nowait",
         "--streamrate=5", f"--state-basedir={tmp_path}"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=tmp_path, env={**os.environ, "MAVPROXY_NO_CONSOLE": "1"})
    try:
        hb = lambda: observer.of_type("HEARTBEAT")  # noqa: E731
        assert wait_for(observer, hb, 10)
        # MAVProxy announces the vehicle once it has seen its heartbeat.
        assert read_until(proc, "online system 1", 20), "MAVProxy did not see the boat"
        proc.stdin.write("mode GUIDED\n")
        proc.stdin.flush()
        assert wait_for(observer, lambda: hb()[-1].custom_mode == 15, 15), "MAVProxy did not set GUIDED"
        proc.stdin.write("arm throttle\n")
        proc.stdin.flush()
        assert wait_for(observer, lambda: hb()[-1].base_mode & 128, 15), "MAVProxy did not arm"
        proc.stdin.write("exit\n")
        proc.stdin.flush()
        out, _ = proc.communicate(timeout=30)
        assert "ARMED" in out
    finally:
        if proc.poll() is None:
            proc.kill()
        observer.close()


STATUS_MESSAGES = ("SYS_STATUS", "EKF_STATUS_REPORT", "BATTERY_STATUS", "SERVO_OUTPUT_RAW", "RC_CHANNELS",
                   "NAV_CONTROLLER_OUTPUT", "POSITION_TARGET_GLOBAL_INT")


def test_mavproxy_decodes_the_status_telemetry(sitl, tmp_path):
    """MAVProxy's own decoder keeps the last message of each type; `status NAME` prints it."""
    proc = subprocess.Popen(
        [str(BIN / "mavproxy.py"), f"--master=tcp:127.0.0.1:{sitl[0]}", "--nowait",
         "--streamrate=5", f"--state-basedir={tmp_path}"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=tmp_path, env={**os.environ, "MAVPROXY_NO_CONSOLE": "1"})
    try:
        seen = read_until(proc, "online system 1", 20)
        assert seen, "MAVProxy did not see the boat"
        missing = set(STATUS_MESSAGES)
        deadline = time.monotonic() + 60
        next_ask = time.monotonic()
        while missing and time.monotonic() < deadline:
            if time.monotonic() >= next_ask:  # ask at most once a second, reading meanwhile
                # Navigating (GUIDED) gives NAV_CONTROLLER_OUTPUT and the target; asked again
                # until they arrive, since MAVProxy drops a mode change sent before it knows the modes.
                if missing & {"NAV_CONTROLLER_OUTPUT", "POSITION_TARGET_GLOBAL_INT"}:
                    proc.stdin.write("mode GUIDED\n")
                proc.stdin.write(f"status {' '.join(sorted(missing))}\n")
                proc.stdin.flush()
                next_ask = time.monotonic() + 1.0
            ready, _, _ = select.select([proc.stdout], [], [], max(0.0, next_ask - time.monotonic()))
            if ready:
                seen += os.read(proc.stdout.fileno(), 65536).decode(errors="replace")
                missing -= {name for name in missing if re.search(rf"\b{name} {{", seen)}
        assert not missing, f"MAVProxy did not decode {sorted(missing)}"
        # its fence module reads SYS_STATUS's geofence health: a boat with no fence is no breach
        assert "fence breach" not in seen.lower()
        proc.stdin.write("exit\n")
        proc.stdin.flush()
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()


MAVSDK_SCRIPT = r'''
import asyncio, sys, warnings
warnings.simplefilter("ignore")
from mavsdk import System

async def main(port):
    drone = System()
    await drone.connect(system_address=f"tcpout://127.0.0.1:{port}")
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    async for pos in drone.telemetry.position():
        print(f"POSITION {pos.latitude_deg:.7f} {pos.longitude_deg:.7f}", flush=True)
        break
    await drone.action.arm()
    async for armed in drone.telemetry.armed():
        if armed:
            print("ARMED", flush=True)
            break
    # MAVSDK's goto is DO_REPOSITION as COMMAND_INT (yaw NaN), which Rover takes in GUIDED
    await drone.action.goto_location(pos.latitude_deg + 0.0003, pos.longitude_deg, pos.absolute_altitude_m,
                                     float("nan"))
    print("GOTO ACCEPTED", flush=True)

asyncio.run(asyncio.wait_for(main(int(sys.argv[1])), 60))
'''


def test_mavsdk_reads_position_arms_and_goes_to_a_location(sitl, tmp_path):
    script = tmp_path / "mavsdk_client.py"
    script.write_text(MAVSDK_SCRIPT)
    observer = MavClient.tcp(sitl[1], sysid=250)
    observer.send(observer.mav.command_long_encode(2, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0))
    assert wait_for(observer, lambda: observer.of_type("HEARTBEAT") and observer.of_type("HEARTBEAT")[-1].custom_mode == 15, 10)
    res = subprocess.run([sys.executable, str(script), str(sitl[1])], capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    m = re.search(r"POSITION (\S+) (\S+)", res.stdout)
    assert m, res.stdout
    lat, lon = float(m.group(1)), float(m.group(2))
    # Boat 2 starts 10 m east of the fleet origin (-35.363261, 149.165230).
    assert abs(lat - -35.363261) < 1e-5 and abs(lon - 149.165340) < 2e-5
    assert "ARMED" in res.stdout and "GOTO ACCEPTED" in res.stdout
    assert wait_for(observer, lambda: observer.of_type("HEARTBEAT") and
                    observer.of_type("HEARTBEAT")[-1].base_mode & 128, 5)
    goal = round((lat + 0.0003) * 1e7)
    assert wait_for(observer, lambda: any(abs(t.lat_int - goal) < 20
                                          for t in observer.of_type("POSITION_TARGET_GLOBAL_INT")), 5)
    observer.close()
