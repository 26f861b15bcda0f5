"""Emulated radio links under data-plane subscriptions: delay, range cutoff, per-boat
overrides, corruption as frame-check failures, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.config import ConfigError, from_dict
from bridge.dataplane import DataPlane
from bridge.link_classes import DataplaneLinkConfig, MavlinkLinkConfig
from bridge.linkem import LinkEmulator
from bridge.payload import NeighbourState
from bridge.pubsub import InProcessBus
from bridge.rng import RngStreams
from bridge.stream_links import StreamLinks


def _state(sysid: int, t_us: int) -> NeighbourState:
    nan = math.nan
    return NeighbourState(sysid, t_us, 0.0, 0.0, 0.0, 0.0, 0.0, nan, nan, nan, -1, nan, nan)


class Air:
    """Boats at fixed positions on an in-process bus, a receiver at boat 1, a settable clock."""

    def __init__(self, cfg: dict, positions: dict[int, tuple[float, float]], seed: int = 3) -> None:
        self.now_us = 0
        self.pos = {k: np.array(v, dtype=float) for k, v in positions.items()}
        self.cfg = from_dict(DataplaneLinkConfig, cfg, source="test")
        bus = InProcessBus()
        self.links = StreamLinks(self.cfg, 1, RngStreams(seed), lambda: self.now_us, self.distance_m)
        self.rx = DataPlane(bus.session(), links=self.links)
        self.sub = self.rx.subscribe("state")
        tx = DataPlane(bus.session())
        self.pubs = {s: tx.publisher("state", s) for s in positions if s != 1}

    def distance_m(self, a, b, at_us) -> float:
        return float(np.hypot(*(self.pos[a] - self.pos[b])))

    def run(self, seconds: float, rate_hz: float = 10.0) -> list[tuple[int, int, int]]:
        """Every sender publishes at `rate_hz`; (delivery time, sender, stamp) of what arrives."""
        got = []
        step_us = int(1e6 / rate_hz)
        for k in range(int(seconds * rate_hz) + 1):
            if k < seconds * rate_hz:
                for s, pub in self.pubs.items():
                    pub.put(_state(s, self.now_us))
            got.extend((self.now_us, m.sysid, m.time_us) for m in self.sub.poll())
            self.now_us += step_us
        return got


def test_samples_wait_out_the_link_delay_in_sim_time():
    air = Air({"state": {"delay_s": 0.3}}, {1: (0, 0), 2: (10, 0)})
    got = air.run(2.0)
    assert got and all(t - stamp == 300_000 for t, _, stamp in got)
    assert air.rx.snapshot()["state"]["lost"] == 0


def test_no_sample_crosses_a_link_beyond_the_communication_range_and_loss_rises_with_distance():
    air = Air({"state": {"comm_range_m": 100, "range_loss_start_m": 50, "range_loss_at_range": 0.8}},
              {1: (0, 0), 2: (20, 0), 3: (90, 0), 4: (150, 0)})
    got = air.run(60.0)
    heard = {s: sum(1 for _, x, _ in got if x == s) for s in (2, 3, 4)}
    sent = 600
    assert heard[2] == sent  # inside the loss-free radius
    assert heard[4] == 0  # beyond range
    assert 0.25 < heard[3] / sent < 0.5  # 90 m: loss 0.8 * 40 / 50 = 0.64
    by_sender = {s: em.counters for _, s, _, em in air.links.emulators}
    assert by_sender[4].out_of_range == sent
    air.pos[4] = np.array([60.0, 0.0])  # boat 4 comes into range: the link comes back
    assert any(s == 4 for _, s, _ in air.run(5.0))


def test_a_per_boat_override_replaces_the_class_model_on_links_to_and_from_that_boat():
    cfg = {"state": {"delay_s": 0.1},
           "overrides": [{"sysid": 3, "link": "state", "model": {"loss": "bernoulli", "loss_prob": 1.0}}]}
    air = Air(cfg, {1: (0, 0), 2: (5, 0), 3: (5, 5)})
    got = air.run(3.0)
    assert {s for _, s, _ in got} == {2}
    links = air.cfg
    assert links.model("state", 3, 2).loss_prob == 1.0 and links.model("state", 2, 3).loss_prob == 1.0
    assert links.model("state", 2, 1).delay_s == 0.1 and links.model("state", 2, 2) is None
    assert links.model("truth", 2, 1) is None


def test_corrupted_samples_fail_the_frame_check_and_are_counted_not_delivered():
    air = Air({"state": {"corrupt_prob": 1.0}}, {1: (0, 0), 2: (5, 0)})
    assert air.run(2.0) == []
    snap = air.rx.snapshot()["state"]
    assert snap["decode_errors"] == 20 and snap["received"] == 0


def test_same_seed_same_deliveries_and_another_seed_others():
    cfg = {"state": {"delay_s": 0.05, "jitter": "normal", "jitter_s": 0.02, "loss": "gilbert_elliott",
                     "ge_good_to_bad": 0.1, "ge_bad_to_good": 0.3}}
    pos = {1: (0, 0), 2: (5, 0), 3: (0, 7)}
    a, b, c = (Air(cfg, pos, seed).run(20.0) for seed in (5, 5, 6))
    assert a == b and a != c
    assert 0 < len(a) < 400


def test_overrides_naming_a_class_of_another_section_are_refused():
    with pytest.raises(ConfigError, match="up"):
        from_dict(DataplaneLinkConfig, {"overrides": [{"sysid": 2, "link": "up", "model": {}}]}, source="s.yaml")
    with pytest.raises(ConfigError, match="state"):
        from_dict(MavlinkLinkConfig, {"overrides": [{"sysid": 2, "link": "state", "model": {}}]}, source="s.yaml")
    m = from_dict(MavlinkLinkConfig, {"overrides": [{"sysid": 2, "link": "down", "model": {"delay_s": 1}}]}, source="s")
    assert m.classes() == ["mavlink_down"] and m.model("down", 2).delay_s == 1 and m.model("down", 1) is None


def test_radio_positions_answer_by_the_time_of_sending_and_know_no_strangers():
    from bridge.stream_links import RadioPositions

    pos = RadioPositions((0.0, 0.0), keep_ticks=3)
    assert pos.distance_m(1, 2) is None  # nothing recorded yet
    for t in range(5):
        pos.record(t * 100, [1, 2], [(0.0, 0.0), (3.0 * t, 4.0 * t)])
    assert pos.distance_m(1, 2) == 20.0 and pos.distance_m(2, None) == 20.0
    assert pos.distance_m(1, 2, at_us=350) == 15.0  # as last recorded at or before 350
    assert pos.distance_m(1, 2, at_us=0) == 10.0  # older than kept: the oldest kept
    assert pos.distance_m(1, 99) is None


def test_a_forged_stamp_cannot_crash_or_skew_a_link():
    air = Air({"state": {"delay_s": 0.2}}, {1: (0, 0), 2: (5, 0)})
    air.now_us = 5_000_000
    for stamp in (-2**63, 0, 2**62):  # far past, long ago, the future
        air.pubs[2].put(_state(2, stamp))
    got = []
    for _ in range(5):
        air.now_us += 100_000
        got.extend(air.sub.poll())
    assert [m.time_us for m in got] == [0]  # the stamps outside [0, limits.time_us] are refused...
    assert air.rx.snapshot()["state"]["rejected"] == {"out_of_bounds": 2}
    assert all(lat == 200_000 for lat in air.links.emulators[0][3].latencies_us)  # ...after the link, unskewed
    assert len(air.links.emulators[0][3].latencies_us) == 3


def test_two_overrides_for_one_boat_and_link_are_refused():
    with pytest.raises(ConfigError, match="boat 2 has two models for link 'state'"):
        from_dict(DataplaneLinkConfig, {"overrides": [{"sysid": 2, "link": "state", "model": {}},
                                                      {"sysid": 2, "link": "state", "model": {"delay_s": 1}}]},
                  source="s.yaml")


def test_each_sample_is_handed_out_at_the_first_poll_after_its_link_delivers_it():
    """Jitter and reordering move a link's next delivery earlier than what it already
    holds: each subscription must still hand every sample out at the first poll at or after
    its emulator's delivery time, sender by sender. The reference is one bare emulator per
    sender on the same RNG stream, fed the same samples and asked at every poll."""
    model = {"delay_s": 0.2, "jitter": "uniform", "jitter_s": 0.15, "reorder_prob": 0.3, "reorder_gap_s": 0.4}
    pos = {1: (0, 0), 2: (5, 0), 3: (0, 7), 4: (3, 3)}
    air = Air({"state": model}, pos, seed=11)
    reference = {s: LinkEmulator(air.cfg.model("state", s, 1), RngStreams(11).stream(f"link/state/{s}->1"))
                 for s in air.pubs}
    got, expected = [], []
    for k in range(400):  # a poll every 10 ms, a sample from each sender every 100 ms
        if k % 10 == 0 and k < 300:
            for s, pub in air.pubs.items():
                pub.put(_state(s, air.now_us))
                reference[s].submit(b"", air.now_us, tag=(s, air.now_us))
        got.extend((air.now_us, m.sysid, m.time_us) for m in air.sub.poll())
        for s in sorted(reference):
            expected.extend((air.now_us, *tag) for tag, _ in reference[s].due(air.now_us))
        air.now_us += 10_000
    assert got == expected
    assert len(got) == 3 * 30  # every sample delivered
    assert sum(em.counters.reordered for em in reference.values()) > 0  # and some overtaken


def test_a_lagging_receiver_admitting_what_each_sender_had_sent_hears_as_in_lock_step():
    """A receiver stepping behind its senders (a planner process) finds later ticks' samples
    already arrived; admitting at each tick only what each sender had published by then
    (`admit_until`), every sample enters its link at the tick it was sent, so it is heard
    at the same tick as in lock-step."""
    cfg = {"state": {"delay_s": 0.05, "jitter": "normal", "jitter_s": 0.03, "loss": "gilbert_elliott",
                     "ge_good_to_bad": 0.1, "ge_bad_to_good": 0.3}}
    pos = {1: (0, 0), 2: (5, 0), 3: (0, 7)}
    in_lock_step = Air(cfg, pos).run(3.0)
    air = Air(cfg, pos)
    step_us, ticks = 100_000, 31
    for k in range(ticks - 1):  # every sample is out before the receiver steps its first tick
        for s, pub in air.pubs.items():
            pub.put(_state(s, k * step_us))
    lagging = []
    for k in range(ticks):
        air.now_us = k * step_us
        air.sub.admit_until({s: min(k + 1, ticks - 1) for s in air.pubs})
        lagging.extend((air.now_us, m.sysid, m.time_us) for m in air.sub.poll())
    assert lagging == in_lock_step and len(lagging) > 20
