"""`usv-swarm linkem` between two real UDP sockets on loopback: delay and loss."""

from __future__ import annotations

import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

CLI = Path(sys.executable).parent / "usv-swarm"


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_proxy_adds_the_configured_delay_and_loss_over_udp():
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    listen_port = _free_udp_port()
    proc = subprocess.Popen([str(CLI), "linkem", "--listen", f"udpin:127.0.0.1:{listen_port}",
                             "--forward", f"udpout:127.0.0.1:{server.getsockname()[1]}",
                             "--delay-s", "0.05", "--loss-prob", "0.2", "--seed", "3"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert "listening on" in proc.stdout.readline()
        warm = time.monotonic() + 10.0  # until the proxy forwards (its first loop can lag)
        while time.monotonic() < warm:
            client.sendto(b"\xff\xff\xff\xff", ("127.0.0.1", listen_port))
            if select.select([server], [], [], 0.2)[0]:
                break
        while select.select([server], [], [], 0.3)[0]:  # until the warm-up packets stop coming
            server.recvfrom(64)
        sent_at, delays, got = {}, [], set()
        n = 300

        def drain(timeout_s: float) -> None:
            while select.select([server], [], [], timeout_s)[0]:
                data, _ = server.recvfrom(64)
                k = int.from_bytes(data, "big")
                if k in sent_at:  # not a late warm-up packet
                    got.add(k)
                    delays.append(time.monotonic() - sent_at[k])
                timeout_s = 0.0

        for k in range(n):
            sent_at[k] = time.monotonic()
            client.sendto(k.to_bytes(4, "big"), ("127.0.0.1", listen_port))
            drain(0.005)  # read while sending: arrival times are real
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            drain(0.05)
        loss = 1 - len(got) / n
        assert 0.13 < loss < 0.27
        delays.sort()
        # the configured 50 ms, late by at most what a loaded 2-core VM's scheduler adds (a
        # missing delay, or one applied twice, still fails)
        assert 0.048 < delays[len(delays) // 2] < 0.08
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=20)
        client.close()
        server.close()
    assert "listen->forward: sent" in out and "lost" in out and "forward->listen" in out, (out, err)


def _free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_proxy_delays_both_directions_between_pymavlink_and_a_sitl_boat_over_tcp():
    from pymavlink import mavutil

    sitl = subprocess.Popen([str(CLI), "sitl", "--count", "1", "--base-port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proxy = None
    try:
        line = sitl.stdout.readline()
        assert "mavlink=tcp:" in line, line
        boat = line.split("mavlink=")[1].strip()
        port = _free_tcp_port()
        proxy = subprocess.Popen([str(CLI), "linkem", "--listen", f"tcpin:127.0.0.1:{port}", "--forward", boat,
                                  "--delay-s", "0.1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert "listening on" in proxy.stdout.readline()
        gcs = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255)
        assert gcs.wait_heartbeat(timeout=10) is not None
        round_trips = []
        for _ in range(5):
            start = time.monotonic()
            gcs.mav.param_request_read_send(1, 1, b"FRAME_CLASS", -1)
            reply = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
            assert reply is not None and reply.param_id == "FRAME_CLASS" and reply.param_value == 2
            round_trips.append(time.monotonic() - start)
        round_trips.sort()
        assert 0.2 <= round_trips[2] < 0.26  # 100 ms each way, through a real TCP proxy
        gcs.close()
    finally:
        for p in (proxy, sitl):
            if p is not None:
                p.terminate()
                p.communicate(timeout=20)


def test_bad_link_models_are_refused_by_name(tmp_path):
    bad_flag = subprocess.run([str(CLI), "linkem", "--listen", "udpin:127.0.0.1:0", "--forward", "udpout:127.0.0.1:9",
                               "--loss-prob", "1.5"], capture_output=True, text=True, timeout=60)
    assert bad_flag.returncode == 2 and "loss_prob" in bad_flag.stderr
    link = tmp_path / "link.yaml"
    link.write_text("upp: {delay_s: 0.1}\n")
    bad_file = subprocess.run([str(CLI), "linkem", "--listen", "udpin:127.0.0.1:0", "--forward", "udpout:127.0.0.1:9",
                               "--link", str(link)], capture_output=True, text=True, timeout=60)
    assert bad_file.returncode == 2 and "upp" in bad_file.stderr and str(link) in bad_file.stderr


@pytest.mark.parametrize("body, message", [
    ("both: 5\n", "both: must be a mapping of link-model fields"),
    ("up: [1, 2]\n", "up: must be a mapping of link-model fields"),
    ("both: {delay_s: [1]}\n", "both.delay_s: must be a number, got [1]"),
    ("down: {queue_bytes: 1.5}\n", "down.queue_bytes: must be an integer, got 1.5"),
    ("both: {jitter: lots}\n", "both.jitter: must be one of"),
    ("- 1\n", "top level must be a mapping, got list"),
    ("3: {delay_s: 1}\n", "3: unknown sections"),
])
def test_every_link_file_option_is_type_checked_by_name(tmp_path, body, message):
    link = tmp_path / "link.yaml"
    link.write_text(body)
    res = subprocess.run([str(CLI), "linkem", "--listen", "udpin:127.0.0.1:0", "--forward", "udpout:127.0.0.1:9",
                          "--link", str(link)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    assert f"{link}: {message}" in res.stderr, res.stderr


def test_an_endpoint_that_cannot_be_opened_is_named():
    res = subprocess.run([str(CLI), "linkem", "--listen", "udpin:999.1.1.1:14550", "--forward", "udpout:127.0.0.1:9"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "cannot open udpin://999.1.1.1:14550" in res.stderr, res.stderr


def test_a_link_file_sets_each_direction_on_its_own(tmp_path):
    link = tmp_path / "link.yaml"
    link.write_text("up: {delay_s: 0.08}\ndown: {loss: bernoulli, loss_prob: 1.0}\n")
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    listen_port = _free_udp_port()
    proc = subprocess.Popen([str(CLI), "linkem", "--listen", f"udpin:127.0.0.1:{listen_port}",
                             "--forward", f"udpout:127.0.0.1:{server.getsockname()[1]}", "--link", str(link)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert "listening on" in proc.stdout.readline()
        delays = []
        for k in range(10):
            start = time.monotonic()
            client.sendto(bytes([k]), ("127.0.0.1", listen_port))
            assert select.select([server], [], [], 5.0)[0], "nothing forwarded"
            data, back = server.recvfrom(64)
            delays.append(time.monotonic() - start)
            server.sendto(data, back)  # the reply direction loses everything
        assert min(delays) >= 0.079
        assert not select.select([client], [], [], 0.3)[0]
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=20)
        client.close()
        server.close()
    assert "forward->listen: sent 10 delivered 0 lost 10" in out, (out, err)
