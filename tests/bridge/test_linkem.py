"""Link emulation against its model: statistics over many packets, determinism, MAVLink."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.config import ConfigError, from_dict
from bridge.linkem import PACKET_OVERHEAD_BYTES, EmulatedTransport, LinkEmulator, LinkModel
from bridge.mavlink_codec import FrameParser, MavlinkEncoder
from bridge.mavlink_link import FrameSplitter, MavlinkLink
from bridge.rng import RngStreams
from bridge.transport import InProcessTransport

N = 20000


def _run(model: LinkModel, n: int = N, period_us: int = 1000, size: int = 40, seed: int = 1, distance=None):
    em = LinkEmulator(model, RngStreams(seed).stream("link/test"))
    out = []
    for k in range(n):
        em.submit(k.to_bytes(4, "big") + bytes(size - 4), k * period_us, distance)
        out.extend(em.due(k * period_us))
    out.extend(em.due(10**15))
    return em, [int.from_bytes(d[:4], "big") for _, d in out]


def test_bernoulli_loss_rate_matches():
    em, got = _run(LinkModel(loss="bernoulli", loss_prob=0.2))
    rate = 1 - len(got) / N
    assert abs(rate - 0.2) < 4 * math.sqrt(0.2 * 0.8 / N)
    assert em.counters.lost == N - len(got)


def test_gilbert_elliott_bursts_have_the_configured_mean_length_and_rate():
    model = LinkModel(loss="gilbert_elliott", ge_good_to_bad=0.02, ge_bad_to_good=0.25, ge_loss_bad=1.0)
    _, got = _run(model, n=100000)
    delivered = np.zeros(100000, dtype=bool)
    delivered[got] = True
    lost = ~delivered
    edges = np.diff(np.r_[0, lost.astype(int), 0])
    bursts = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
    assert bursts.mean() == pytest.approx(1 / 0.25, rel=0.08)  # geometric, mean 1 / p(bad->good)
    stationary_bad = 0.02 / (0.02 + 0.25)
    assert lost.mean() == pytest.approx(stationary_bad, rel=0.1)


def test_delay_and_normal_jitter_percentiles():
    em, _ = _run(LinkModel(delay_s=0.1, jitter="normal", jitter_s=0.01), period_us=50_000, n=5000)
    lat = np.asarray(em.latencies_us) / 1e6
    # order is kept, which can only push packets later; with 50 ms spacing it never binds
    assert np.median(lat) == pytest.approx(0.1, abs=0.001)
    assert np.percentile(lat, 84.13) - np.median(lat) == pytest.approx(0.01, rel=0.08)


def test_correlated_pareto_jitter_has_a_heavy_right_tail():
    em, _ = _run(LinkModel(delay_s=0.05, jitter="pareto", jitter_s=0.005, jitter_correlation=0.5),
                 period_us=100_000, n=5000)
    lat = np.asarray(em.latencies_us) / 1e6
    assert lat.min() >= 0.05 and np.percentile(lat, 99) - np.median(lat) > 3 * (np.median(lat) - 0.05)


def test_bandwidth_limits_throughput_and_queues_then_drops_at_the_tail():
    model = LinkModel(bandwidth_bps=80_000, queue_bytes=2000)  # 10 kB/s; 100 B packets every 5 ms = 20 kB/s offered
    em, got = _run(model, n=4000, period_us=5000, size=100)
    seconds = 4000 * 0.005
    assert len(got) * 100 / seconds == pytest.approx(10_000, rel=0.05)
    assert em.counters.queue_drops == pytest.approx(2000, rel=0.05)
    lat = np.asarray(em.latencies_us) / 1e6
    assert lat.min() == pytest.approx(0.01, abs=1e-6)  # 100 B at 80 kbit/s
    assert lat.max() <= (2000 + 100) * 8 / 80_000 + 1e-3  # never more than a full queue


def test_duplication_and_reordering_rates():
    em, got = _run(LinkModel(duplicate_prob=0.1, reorder_prob=0.05, reorder_gap_s=0.01))
    assert em.counters.duplicated / N == pytest.approx(0.1, abs=4 * math.sqrt(0.09 / N))
    assert len(got) == N + em.counters.duplicated
    inversions = sum(1 for a, b in zip(got, got[1:]) if b < a)
    assert inversions > 0 and em.counters.reordered > 0.04 * N


def test_corruption_flips_a_bit_that_mavlink_reports_as_a_crc_error():
    a, b = InProcessTransport.pair()
    clock = {"us": 0}
    em = LinkEmulator(LinkModel(corrupt_prob=1.0), RngStreams(3).stream("link/corrupt"))
    tx = EmulatedTransport(a, em, None, lambda: clock["us"])
    enc = MavlinkEncoder(1, 1)
    for _ in range(200):
        tx.send(enc.encode(M.MAVLink_heartbeat_message(11, 3, 0, 0, 4, 3)))
    parser = FrameParser()
    frames = [f for _, data in b.poll() for f in parser.feed(data)]
    bad = parser.counters.crc_errors + parser.counters.bad_flags + parser.counters.unknown_ids
    assert em.counters.corrupted == 200 and len(frames) < 200 and bad > 100


def test_outages_and_range_cut_the_link():
    em, got = _run(LinkModel(outages_s=((5.0, 8.0),)), n=10000)
    assert em.counters.outage_drops == 3000 and all(not 5000 <= k < 8000 for k in got)
    far, g1 = _run(LinkModel(comm_range_m=500.0), n=1000, distance=600.0)
    assert g1 == [] and far.counters.out_of_range == 1000
    mid, g2 = _run(LinkModel(comm_range_m=500.0, range_loss_start_m=100.0, range_loss_at_range=0.8),
                   n=20000, distance=300.0)
    assert 1 - len(g2) / 20000 == pytest.approx(0.4, abs=0.02)  # linear: halfway to the range


@pytest.mark.parametrize("direction", ["out", "in"])
def test_an_emulated_transport_asks_the_distance_only_for_a_range_model(direction):
    """Both directions: a range model gets the distance (beyond the range nothing passes,
    well inside everything does); any other model never asks (a position look-up per packet
    that would change nothing)."""
    def run(model: LinkModel, distance_m: float) -> tuple[int, int]:
        a, b = InProcessTransport.pair()
        asked = []
        em = LinkEmulator(model, RngStreams(1).stream("x"))
        tx = EmulatedTransport(a, em if direction == "out" else None, em if direction == "in" else None,
                               lambda: 0, lambda: asked.append(1) or distance_m)
        for k in range(20):
            if direction == "out":
                tx.send(bytes([k + 1]))
            else:
                b.send(bytes([k + 1]))
        got = b.poll() if direction == "out" else tx.poll()
        return len(got), len(asked)

    assert run(LinkModel(comm_range_m=100.0), 150.0)[0] == 0
    delivered, asked = run(LinkModel(comm_range_m=100.0), 50.0)
    assert delivered == 20 and asked > 0
    assert run(LinkModel(delay_s=0.0, loss="bernoulli", loss_prob=0.0), 150.0) == (20, 0)


def test_only_a_range_model_makes_the_links_need_the_boats_positions():
    from bridge.config import from_dict
    from usv_swarm.mission_config import MissionConfig

    def ranged(extra: dict) -> bool:
        return from_dict(MissionConfig, {"fleet": {"count": 2}, **extra}, source="test").ranged_links()

    assert not ranged({})
    assert not ranged({"radio": {"loss": "bernoulli", "loss_prob": 0.3, "delay_s": 1.0}})
    assert ranged({"radio": {"comm_range_m": 300.0}})
    assert ranged({"mode": "per_boat", "dataplane_link": {"overrides": [
        {"sysid": 2, "link": "tracks", "model": {"comm_range_m": 50.0}}]}})
    assert ranged({"mavlink_link": {"overrides": [{"sysid": 1, "link": "down", "model": {"comm_range_m": 50.0}}]}})
    assert not ranged({"mavlink_link": {"up": {"delay_s": 0.5}}, "dataplane_link": {"state": {"loss_prob": 0.5}}})


def test_same_seed_same_deliveries_and_another_seed_differs():
    model = LinkModel(delay_s=0.02, jitter="uniform", jitter_s=0.01, loss="bernoulli", loss_prob=0.1,
                      duplicate_prob=0.05, reorder_prob=0.05)
    a, ga = _run(model, n=3000, seed=7)
    b, gb = _run(model, n=3000, seed=7)
    c, gc = _run(model, n=3000, seed=8)
    assert ga == gb and a.latencies_us == b.latencies_us
    assert ga != gc


def test_emulated_transport_delays_delivery_in_sim_time():
    a, b = InProcessTransport.pair()
    clock = {"us": 0}
    tx = EmulatedTransport(a, LinkEmulator(LinkModel(delay_s=0.25), RngStreams(1).stream("x")), None,
                           lambda: clock["us"])
    tx.send(b"hello")
    assert b.poll() == []
    clock["us"] = 249_999
    tx.poll()
    assert b.poll() == []
    clock["us"] = 250_000
    tx.poll()
    assert [d for _, d in b.poll()] == [b"hello"]


def test_an_hour_of_delay_at_a_high_rate_holds_bounded_memory_and_counts_the_drops():
    """`--delay-s 3600`: nothing is delivered for an hour, so without a bound every packet
    would be held. With a 1 MiB bound, 100k 200-byte packets keep at most 1 MiB in flight
    and the rest are counted as in-flight drops."""
    bound = 1024 * 1024
    em = LinkEmulator(LinkModel(delay_s=3600.0, max_in_flight_bytes=bound), RngStreams(1).stream("l"))
    packet = bytes(200)
    for i in range(100_000):
        em.submit(packet, i * 10)  # 100k packets/s of sim time
    held = em.in_flight
    assert held == bound // (len(packet) + PACKET_OVERHEAD_BYTES)
    assert em.counters.in_flight_drops == 100_000 - held
    assert len(em.due(3600 * 10**6 + 10**6)) == held  # what was kept is delivered, in time
    em.submit(packet, 3602 * 10**6)  # and room is made again once delivered
    assert em.in_flight == 1 and em.counters.in_flight_drops == 100_000 - held


def test_a_latency_window_keeps_only_recent_latencies():
    em = LinkEmulator(LinkModel(), RngStreams(1).stream("l"), latency_window=1000)
    for i in range(10_000):
        em.submit(b"x", i)
        em.due(i)
    assert em.counters.delivered == 10_000 and 1000 <= len(em.latencies_us) <= 2000


def test_bad_link_config_is_named():
    with pytest.raises(ConfigError, match=r"link\.loss_prob: must be <= 1, got 1.5"):
        from_dict(LinkModel, {"loss_prob": 1.5}, source="s.yaml", path="link")
    with pytest.raises(ConfigError, match="outage windows"):
        from_dict(LinkModel, {"outages_s": [[5, 2]]}, source="s.yaml", path="link")


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(1, 40), min_size=1, max_size=30), st.lists(st.integers(1, 200), min_size=1, max_size=60))
def test_a_stream_cut_anywhere_is_regrouped_into_whole_frames_before_the_link(lengths, cuts):
    enc = MavlinkEncoder(1, 1)
    frames = [enc.encode(M.MAVLink_statustext_message(6, b"x" * n)) for n in lengths]
    stream = b"".join(frames)
    chunks, pos = [], 0
    for c in cuts:
        chunks.append(stream[pos:pos + c])
        pos += c
    chunks.append(stream[pos:])
    split = FrameSplitter()
    got = [f for chunk in chunks if chunk for f in split("peer", chunk)]
    assert got == frames


def test_a_lossy_inbound_link_over_a_stream_loses_whole_frames():
    a, b = InProcessTransport.pair()
    clock = {"us": 0}
    em = LinkEmulator(LinkModel(loss="bernoulli", loss_prob=0.3), RngStreams(4).stream("link/down"))
    rx = EmulatedTransport(b, None, em, lambda: clock["us"], split=FrameSplitter())
    enc = MavlinkEncoder(1, 1)
    stream = b"".join(enc.encode(M.MAVLink_heartbeat_message(11, 3, 0, 0, 4, 3)) for _ in range(300))
    for k in range(0, len(stream), 7):  # a stream transport's arbitrary chunks
        a.send(stream[k:k + 7])
    parser = FrameParser()
    frames = [f for _, data in rx.poll() for f in parser.feed(data)]
    assert rx.offered_in == 300 and len(frames) == em.counters.delivered
    assert 0.2 < 1 - len(frames) / 300 < 0.4
    assert parser.counters.crc_errors == parser.counters.garbage_bytes == 0  # nothing half-lost


def test_a_link_over_an_emulated_transport_skips_idle_polls_and_misses_nothing():
    """`idle` lets a MavlinkLink skip a poll only while nothing is due either way: a delayed
    frame still leaves, and a delayed frame still arrives, at its due time."""
    a, b = InProcessTransport.pair()
    clock = {"us": 0}
    em = lambda: LinkEmulator(LinkModel(delay_s=0.25), RngStreams(1).stream("x"))  # noqa: E731
    tx = EmulatedTransport(a, em(), em(), lambda: clock["us"])
    link = MavlinkLink(tx)
    enc = MavlinkEncoder(1, 1)
    frame = enc.encode(M.MAVLink_heartbeat_message(11, 3, 0, 0, 4, 3))
    assert tx.idle()
    link.send(frame)  # out, due at 0.25 s
    clock["us"] = 100_000
    b.send(frame)  # in, arrives at 0.1 s, due at 0.35 s
    assert not tx.idle() and link.poll() == []  # taken into the inbound emulator
    clock["us"] = 249_999
    assert tx.idle() and link.poll() == [] and b.poll() == []
    clock["us"] = 250_000  # the frame out is due
    assert not tx.idle() and link.poll() == [] and [d for _, d in b.poll()] == [frame]
    clock["us"] = 349_999
    assert tx.idle()
    clock["us"] = 350_000  # the frame in is due
    assert not tx.idle() and [f.raw for _, f in link.poll()] == [frame]
    assert tx.idle()


def test_a_transport_that_cannot_tell_is_never_idle():
    class Opaque:
        def poll(self):
            return []

    assert not EmulatedTransport(Opaque(), None, None, lambda: 0).idle()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 3), min_size=1, max_size=25), st.integers(0, 2**32 - 1))
def test_a_lagging_receiver_capped_at_what_was_sent_delivers_as_in_lock_step(per_tick, seed):
    """A receiver that steps a tick after later ticks' packets have arrived (a planner
    process the boats ran ahead of), capped at each tick to what had been sent by then
    (`admit_in`), submits every packet at the tick it was sent: the same deliveries, at the
    same ticks, as a receiver stepped in lock-step with the sender."""
    model = LinkModel(delay_s=0.03, jitter="uniform", jitter_s=0.02, loss="bernoulli", loss_prob=0.3)
    ticks = list(enumerate(per_tick + [0] * 5))  # a few more ticks for what is still in flight

    def receiver():
        a, b = InProcessTransport.pair()
        clock = {"us": 0}
        return a, EmulatedTransport(b, None, LinkEmulator(model, RngStreams(seed).stream("l")), lambda: clock["us"]), clock

    def send(a, k, n):
        for i in range(n):
            a.send(f"{k}:{i}".encode())

    a, rx, clock = receiver()
    in_lock_step = []
    for k, n in ticks:
        clock["us"] = k * 20_000
        send(a, k, n)
        in_lock_step.append([d for _, d in rx.poll()])
    a, rx, clock = receiver()
    for k, n in ticks:
        send(a, k, n)
    lagging, sent = [], 0
    for k, n in ticks:
        clock["us"] = k * 20_000
        sent += n
        rx.admit_in = sent
        lagging.append([d for _, d in rx.poll()])
        assert rx.arrived_in == sum(per_tick) and rx.offered_in == sent
    assert lagging == in_lock_step


@settings(max_examples=80, deadline=None)
@given(st.sampled_from(["none", "normal", "uniform", "pareto"]), st.floats(0.0, 0.3), st.floats(0.0, 0.2),
       st.floats(0.0, 0.6), st.sampled_from([0, 20_000]), st.floats(0.0, 0.3),
       st.lists(st.tuples(st.integers(0, 1_000_000), st.booleans()), max_size=20),
       st.lists(st.tuples(st.integers(1, 2_000_000), st.booleans()), min_size=1, max_size=20),
       st.integers(0, 2**32 - 1))
def test_no_accepted_packet_comes_out_before_the_earliest_due_bound(jitter, delay_s, jitter_s, loss_prob, bps,
                                                                    duplicate_prob, before, after, seed):
    """`earliest_due_us(now)` bounds when a packet the predicate accepts can come out,
    whatever is submitted after `now`: the planner's lookahead rests on it. Packets keep
    order, so one submitted later comes out no earlier than the last due so far."""
    model = LinkModel(delay_s=delay_s, jitter=jitter, jitter_s=jitter_s, loss="bernoulli", loss_prob=loss_prob,
                      bandwidth_bps=bps, duplicate_prob=duplicate_prob)
    em = LinkEmulator(model, RngStreams(seed).stream("l"))
    now = 1_000_000
    sent = []  # sent time of each packet, by its number

    def submit(at_us: int, accepted: bool) -> None:
        em.submit(bytes([accepted, len(sent) % 256]), at_us, tag=len(sent))
        sent.append(at_us)

    for t, accepted in sorted(before):
        submit(t, accepted)
    em.due(now)
    done = len(em.latencies_us)
    bound = em.earliest_due_us(now, lambda data: data[0] == 1)
    assert bound > now
    for t, accepted in sorted(after):
        submit(now + t, accepted)
    out = em.due(2**62)
    dues = [sent[tag] + lat for (tag, _), lat in zip(out, em.latencies_us[done:])]
    accepted_dues = [d for (_, data), d in zip(out, dues) if data[0] == 1]
    assert all(d >= bound for d in accepted_dues), (bound, accepted_dues)


def test_a_reordering_link_gives_no_earliest_due_bound():
    em = LinkEmulator(LinkModel(delay_s=1.0, reorder_prob=0.1), RngStreams(1).stream("l"))
    em.submit(b"\x01", 0)
    assert em.earliest_due_us(10, lambda data: True) == 11
    # keeping order, nothing in flight: a packet sent from the next microsecond on, 1 s late
    assert LinkEmulator(LinkModel(delay_s=1.0), RngStreams(1).stream("l")).earliest_due_us(10, bool) == 1_000_010


def test_a_capped_link_is_not_idle_while_packets_wait_and_a_peer_leaves_after_its_packets():
    """Packets past `admit_in` make a poll worth doing (a link may skip idle polls), and a
    peer's leaving comes out after the packets it sent before it, once they are admitted."""
    a, b = InProcessTransport.pair()
    clock = {"us": 0}
    rx = EmulatedTransport(b, None, LinkEmulator(LinkModel(), RngStreams(1).stream("l")), lambda: clock["us"])
    rx.admit_in = 0
    a.send(b"one")
    a.send(b"")  # the sender's connection closes (an empty read)
    assert rx.poll() == [] and not rx.idle() and rx.arrived_in == 1 and rx.offered_in == 0
    rx.admit_in = 1
    assert [d for _, d in rx.poll()] == [b"", b"one"]  # the leaving passes once "one" entered the link
    assert rx.idle()


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["none", "normal", "uniform", "pareto"]), st.floats(0.0, 0.5), st.floats(0.0, 0.2),
       st.sampled_from([0.0, 0.4]), st.sampled_from(["none", "bernoulli"]), st.floats(0.0, 1.0),
       st.lists(st.integers(0, 30_000), min_size=1, max_size=80), st.integers(0, 2**32 - 1))
def test_the_short_path_of_a_plain_model_delivers_as_the_full_one(jitter, delay_s, jitter_s, correlation, loss,
                                                                  loss_prob, gaps_us, seed):
    """A model of delay, jitter and Bernoulli loss alone takes `submit`'s short path: the same
    draws, deliveries, latencies and counters as the full path it skips."""
    model = LinkModel(delay_s=delay_s, jitter=jitter, jitter_s=jitter_s, jitter_correlation=correlation,
                      loss=loss, loss_prob=loss_prob)
    short, full = (LinkEmulator(model, RngStreams(seed).stream("link/test")) for _ in range(2))
    assert short._plain
    full._plain = False  # the full path, for the same model
    got = {id(short): [], id(full): []}
    now_us = 0
    for k, gap in enumerate(gaps_us):
        now_us += gap
        for em in (short, full):
            em.submit(bytes([k % 256]) * 8, now_us, None, tag=k)
            got[id(em)].extend(em.due(now_us))
    for em in (short, full):
        got[id(em)].extend(em.due(10**15))
    assert got[id(short)] == got[id(full)]
    assert list(short.latencies_us) == list(full.latencies_us)
    assert vars(short.counters) == vars(full.counters)
    assert short.rng.random() == full.rng.random()  # the same number of draws


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(["normal", "uniform", "pareto"]), st.sampled_from([0.0, 0.3, 0.9]), st.floats(0.0, 0.5),
       st.floats(1e-4, 0.2), st.integers(0, 2**32 - 1))
def test_jitter_follows_its_correlated_draw(jitter, correlation, delay_s, jitter_s, seed):
    """Each packet's latency is delay + j, with j = c * (the last j) + (1 - c) * a fresh draw,
    held at -delay at the least: computed here from a copy of the link's generator (packets a
    second apart, so order never holds one back)."""
    model = LinkModel(delay_s=delay_s, jitter=jitter, jitter_s=jitter_s, jitter_correlation=correlation)
    em = LinkEmulator(model, RngStreams(seed).stream("link/test"))
    twin = np.random.Generator(type(em.rng.bit_generator)())
    twin.bit_generator.state = em.rng.bit_generator.state
    last, want = 0.0, []
    for k in range(30):
        fresh = (jitter_s * twin.standard_normal() if jitter == "normal" else
                 twin.uniform(-jitter_s, jitter_s) if jitter == "uniform" else jitter_s * twin.pareto(2.5))
        last = correlation * last + (1.0 - correlation) * fresh
        want.append(int(round((delay_s + max(last, -delay_s)) * 1e6)))
        em.submit(b"x", k * 10_000_000)
    em.due(10**15)
    assert list(em.latencies_us) == want


def test_every_link_model_field_is_known_to_the_short_path():
    """`LinkEmulator` takes its short path unless a model has an outage, a range, bursty loss,
    bandwidth, reordering, corruption or duplication; a new model field must be placed in
    that rule (or among the ones it need not test) before it can be used."""
    import dataclasses
    needs_full_path = {"outages_s", "comm_range_m", "range_loss_start_m", "range_loss_at_range", "loss",
                       "ge_good_to_bad", "ge_bad_to_good", "ge_loss_good", "ge_loss_bad", "bandwidth_bps",
                       "queue_bytes", "reorder_prob", "reorder_gap_s", "corrupt_prob", "duplicate_prob"}
    both_paths = {"delay_s", "jitter", "jitter_s", "jitter_correlation", "pareto_shape", "loss_prob",
                  "max_in_flight_bytes"}
    assert {f.name for f in dataclasses.fields(LinkModel)} == needs_full_path | both_paths
