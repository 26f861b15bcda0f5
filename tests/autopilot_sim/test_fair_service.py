"""Fair service: a flooding client, and clients that never read, over real TCP sockets.

Wall-time figures (heartbeat gaps, reply latency at speedup 1) come from
`benchmarks/bench_flood.py`; these tests check the mechanisms in sim time.
"""

from __future__ import annotations

import select
import socket
import threading

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.params import STREAM_GROUPS
from autopilot_sim.scenario import BoatConfig, FleetConfig
from autopilot_sim.sitl_host import SitlHost
from bridge.clock import LockstepClock
from bridge.endpoint import Endpoint
from bridge.net import TCP_SERVER_RECV_BUDGET_BYTES, TcpServerTransport
from tests.autopilot_sim.conftest import make_host
from tests.mavclient import MavClient, run_until


def _port(host, i: int) -> int:
    return int(host.endpoints[i][1].rsplit(":", 1)[1])


def _flood(port: int, stop: threading.Event) -> None:
    """Send COMMAND_LONG frames as fast as TCP takes them, never reading, until `stop`
    (or 30 s of wall time, whichever is first)."""
    mav = M.MAVLink(None, 200, 190)
    burst = b"".join(mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
                     .pack(mav) for _ in range(500))
    with socket.create_connection(("127.0.0.1", port)) as sock:
        sock.settimeout(0.05)
        for _ in range(600):
            if stop.is_set():
                return
            try:
                sock.sendall(burst)
            except (TimeoutError, OSError):
                continue


def test_a_flooding_client_is_read_within_its_budget_and_the_other_boat_answers_at_once():
    host = make_host(count=2)
    stop = threading.Event()
    flooder = threading.Thread(target=_flood, args=(_port(host, 0), stop), daemon=True)
    gcs = MavClient.tcp(_port(host, 1))
    try:
        flooder.start()
        flood_in = host.own_link(0).transport.counters
        assert run_until(host, [gcs], lambda: flood_in.bytes_in > 0, 2.0)
        reads, reply_ticks = [], []
        for _ in range(6):
            before = len(gcs.of_type("COMMAND_ACK"))
            gcs.send(gcs.mav.command_long_encode(2, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))
            for tick in range(1, 26):
                read_before = flood_in.bytes_in
                host.step()
                reads.append(flood_in.bytes_in - read_before)
                gcs.poll()
                if len(gcs.of_type("COMMAND_ACK")) > before:
                    reply_ticks.append(tick)
                    break
            run_until(host, [gcs], lambda: False, 0.4)
        assert reply_ticks == [1] * 6  # answered in the tick the command arrived
        assert max(reads) <= TCP_SERVER_RECV_BUDGET_BYTES and sum(reads) > 0
        hb = gcs.of_type("HEARTBEAT")
        assert len(hb) >= 3 and all(m.get_srcSystem() == 2 for m in hb)
    finally:
        stop.set()
        flooder.join(5)
        gcs.close()
        host.close()


def test_a_client_that_never_reads_loses_stale_telemetry_but_keeps_heartbeats_and_replies():
    fast = {f"SR0_{g}": 50 for g in STREAM_GROUPS}
    cfg = FleetConfig(boats=(BoatConfig(params=fast),))
    host = SitlHost(cfg, seed=1, clock=LockstepClock(), base_port=None)
    server = TcpServerTransport(Endpoint("tcp_server", "127.0.0.1", 0), send_buffer_bytes=4096)
    link = host.attach(0, server, 0)
    sleeper = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sleeper.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sleeper.connect(("127.0.0.1", server.local_address[1]))
    client = MavClient(sleeper)
    try:
        sent = 0
        for _ in range(20):  # 20 s of sim time, one command a second, nothing read
            client.send(client.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0))
            sent += 1
            host.run_for(1.0)
        snap = link.snapshot()
        assert snap.stale_dropped > 0
        assert link.transport.counters.bytes_dropped_out == 0
        assert link.backlog_bytes(link.peers()[0]) > 0
        assert run_until(host, [client], lambda: len(client.of_type("COMMAND_ACK")) == sent
                         and link.backlog_bytes(link.peers()[0]) == 0, 5.0)
        assert len(client.of_type("HEARTBEAT")) >= 20  # not one of the 20 s of heartbeats lost
    finally:
        client.close()
        host.close()


def test_parameter_lists_are_paced_per_link_and_every_client_gets_its_whole_list():
    host = make_host()
    clients = [MavClient.tcp(_port(host, 0), sysid=240 + i) for i in range(3)]
    try:
        run_until(host, clients, lambda: all(c.of_type("HEARTBEAT") for c in clients), 2.0)
        for _ in range(5):  # asking again restarts a client's list, it does not add one
            for c in clients:
                c.send(c.mav.param_request_list_encode(1, 1))
        count = len(host.boats[0].params)
        sent_before = host.own_link(0).counters.frames_out

        def lists_done():
            return all(len({m.param_index for m in c.of_type("PARAM_VALUE")}) == count for c in clients)

        assert run_until(host, clients, lists_done, 5.0)
        params_sent = host.own_link(0).counters.frames_out - sent_before
        telemetry_bound = 200 * 3  # heartbeats and 1 Hz streams to three clients, generously
        assert params_sent <= 3 * count + 10 + telemetry_bound  # one list each, not five
    finally:
        for c in clients:
            c.close()
        host.close()


def test_the_host_reads_frames_prefetched_onto_a_link_whose_socket_is_idle():
    """Three boats on TCP: a command to boat 2 is answered, also when a lock-step reader
    has already prefetched it off the socket (its link holds it, the socket is idle)."""
    host = make_host(count=3)
    clients = {i: MavClient.tcp(_port(host, i)) for i in (1, 2)}
    try:
        run_until(host, clients.values(), lambda: all(c.of_type("HEARTBEAT") for c in clients.values()), 3.0)
        for prefetch in (False, True):
            c = clients[1]
            c.clear()
            c.send(c.mav.command_long_encode(2, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
            link = host.own_link(1)
            if prefetch:
                frames_in = link.counters.frames_in
                for _ in range(100):  # each look waits in the kernel for the command's bytes
                    select.select(link.transport.wait_fds(), [], [], 2.0)
                    link.prefetch()
                    if link.counters.frames_in > frames_in:
                        break
                assert link.counters.frames_in > frames_in  # the command is on the link, off the socket
            assert run_until(host, [c], lambda c=c: any(a.command == M.MAV_CMD_COMPONENT_ARM_DISARM
                                                      for a in c.of_type("COMMAND_ACK")), 1.0)
        assert not clients[2].of_type("COMMAND_ACK")  # nothing asked of boat 3, nothing answered
    finally:
        for c in clients.values():
            c.close()
        host.close()
