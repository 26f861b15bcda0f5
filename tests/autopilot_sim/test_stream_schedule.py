"""The fleet's telemetry schedule (`StreamEngine`, fleet arrays) against the rule it must
keep, written here port by port and message by message: at each tick, every port of a
transmitting boat sends each streamed message whose due time has come, in `STREAMED`
order; that message is then due one interval later, or one interval from now if it fell
behind. Rates change under it (SET_MESSAGE_INTERVAL on, off and back to default,
REQUEST_DATA_STREAM) and boats fall silent and speak again."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim import telemetry
from autopilot_sim.scenario import BoatConfig, FleetConfig
from autopilot_sim.sitl_host import SitlHost
from bridge.clock import LockstepClock
from bridge.mavlink_codec import FrameParser, MavlinkEncoder
from bridge.transport import InProcessTransport

MSGIDS = [m for m in telemetry.STREAMED if m != M.MAVLINK_MSG_ID_AUTOPILOT_VERSION]
INTERVALS_US = [-1, 0, 20_000, 30_000, 100_000, 250_000, 1_000_000]

event = st.one_of(
    st.tuples(st.just("interval"), st.integers(0, 3), st.sampled_from(MSGIDS), st.sampled_from(INTERVALS_US)),
    st.tuples(st.just("stream"), st.integers(0, 3), st.sampled_from([0, 1, 2, 3, 6, 10, 11, 12]),
              st.integers(0, 12)),
    st.tuples(st.just("silent"), st.integers(0, 3), st.booleans(), st.just(0)),
)


class Rig:
    """Three boats, the third signing its frames if `signed`; the first on two links
    (channels 0 and 1): four ports. With `laid`, its telemetry is laid end to end in one
    buffer at every tick where none of the due ports signs (the threshold in ports lowered to
    one); otherwise, and with a signing port due, each port's frames are joined into its
    chunk one by one."""

    def __init__(self, signed: bool, laid: bool) -> None:
        self.signed = signed
        boats = (BoatConfig(), BoatConfig(), BoatConfig(signing_key_hex="42" * 32 if signed else ""))
        self.host = SitlHost(FleetConfig(boats=boats), seed=3, clock=LockstepClock(), base_port=None)
        if laid:
            self.host.streams.laid_end_to_end_min_ports = 1
        self.clients = []
        for index, channel in ((0, 0), (1, 0), (2, 0), (0, 1)):
            boat_end, client_end = InProcessTransport.pair()
            self.host.attach(index, boat_end, channel)
            self.clients.append((client_end, FrameParser(), index + 1))
        self.enc = MavlinkEncoder(255, 190)
        self.last_seq: list[int | None] = [None] * len(self.clients)

    def heard(self, k: int) -> list[int]:
        """The message ids link `k` brought since the last look; every frame a port sends
        (telemetry, acks, texts) takes the next sequence number of that port."""
        transport, parser, sysid = self.clients[k]
        frames = [f for _, data in transport.poll() for f in parser.feed(data)]
        for f in frames:
            assert f.sysid == sysid and f.signed == (self.signed and sysid == 3)
            if self.last_seq[k] is not None:
                assert f.seq == (self.last_seq[k] + 1) & 0xFF, (k, f.msgid)
            self.last_seq[k] = f.seq
        return [f.msgid for f in frames]

    def command(self, k: int, msg) -> None:
        self.clients[k][0].send(self.enc.encode(msg))


def expected_sends(engine, now_us: int) -> tuple[list[list[int]], dict]:
    """What the rule says each port sends at `now_us`, and each port's due times after."""
    sends, dues = [], {}
    for slot, (boat, port) in enumerate(engine.entries):
        sent = []
        if boat.transmitting:
            for msgid, interval in port.schedule:
                t = port.due_us(msgid)
                if now_us >= t:
                    if msgid in telemetry.ROW_BUILDERS or telemetry.BUILDERS[msgid](boat, now_us) is not None:
                        sent.append(msgid)  # (a builder may have nothing to say this time)
                    t += interval
                    if t <= now_us:
                        t = now_us + interval
                dues[(slot, msgid)] = t
        else:
            dues.update({(slot, m): port.due_us(m) for m, _ in port.schedule})
        sends.append(sent)
    return sends, dues


@settings(max_examples=12, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 149), event), max_size=25), st.booleans(), st.booleans())
def test_the_fleet_schedule_sends_what_the_per_port_rule_sends(events, signed, laid):
    rig = Rig(signed, laid)
    host, engine = rig.host, rig.host.streams
    checks = []
    real_send_due = engine.send_due

    def checked_send_due(now_us, on_error):
        for k in range(len(rig.clients)):
            rig.heard(k)  # replies and acks of this tick's commands: not telemetry
        sends, dues = expected_sends(engine, now_us)
        real_send_due(now_us, on_error)
        for slot, (_, port) in enumerate(engine.entries):
            assert [m for m in rig.heard(slot) if m in telemetry.STREAMED] == sends[slot], (now_us, slot)
            assert {m: port.due_us(m) for m, _ in port.schedule} == {m: t for (s, m), t in dues.items() if s == slot}
        checks.append(sum(map(len, sends)))

    engine.send_due = checked_send_due
    by_tick: dict[int, list] = {}
    for tick, ev in events:
        by_tick.setdefault(tick, []).append(ev)
    for tick in range(150):
        for kind, k, a, b in by_tick.get(tick, []):
            sysid = rig.clients[k][2]
            if kind == "interval":
                rig.command(k, M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                              a, b, 0, 0, 0, 0, 0))
            elif kind == "stream":
                rig.command(k, M.MAVLink_request_data_stream_message(sysid, 1, a, b, int(b > 0)))
            else:
                host.boats[sysid - 1].silent = a
        host.step()
    assert len(checks) == 150 and sum(checks) > 0
    host.close()
