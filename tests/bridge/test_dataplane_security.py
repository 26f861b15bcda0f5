"""The secured Zenoh data plane with real sessions: an embedded router in router mode and
client sessions over loopback; TLS certificates made at test time (tests/certs.py)."""

from __future__ import annotations

import os
import stat

import pytest

from bridge import payload as codec
from bridge.config import ConfigError, from_dict
from bridge.dataplane import DataPlaneConfig, DataPlaneFactory
from bridge.zenoh_pubsub import ZenohPubSub
from bridge.zenoh_security import (
    COORDINATOR,
    STATION,
    boat_identity,
    client_settings,
    read_credentials,
)
from tests.certs import Authority
from tests.pubsub_helpers import WAIT_S, collect

REFUSED_TIMEOUT_S = 1.0


def _state(sysid: int, t: int = 0) -> bytes:
    return codec.encode(codec.NeighbourState(sysid, t, 1.0, 2.0, 0.0, 0.0, 0.0), t)


@pytest.fixture
def secured():
    """The default Zenoh data plane: embedded router, generated credentials, access control."""
    factory = DataPlaneFactory(from_dict(DataPlaneConfig, {"transport": "zenoh", "fleet": "f"}))
    assert factory.router_endpoint.startswith("tcp/127.0.0.1:")
    yield factory
    factory.close()


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    ca, stranger = Authority(d / "ca"), Authority(d / "other", "stranger CA")
    return {"ca": ca, "stranger": stranger, "router": ca.issue("router", server=True),
            "boat": ca.issue("boat-1", server=False), "stranger_boat": stranger.issue("boat-1", server=False)}


def _tls_plane(pki, mtls: bool, auth: str = "auto") -> DataPlaneConfig:
    cert, key = pki["router"]
    return from_dict(DataPlaneConfig, {"transport": "zenoh", "fleet": "f", "zenoh": {
        "router_listen": "tls/127.0.0.1:0",
        "security": {"auth": auth, "access_control": auth != "off",
                     "tls": {"root_ca_certificate": pki["ca"].ca_file, "certificate": cert, "private_key": key,
                             "mtls": mtls}}}})


def _client(endpoint: str, settings: dict) -> ZenohPubSub:
    return ZenohPubSub([endpoint], open_timeout_s=REFUSED_TIMEOUT_S, settings=settings)


def test_a_client_without_credentials_or_with_a_wrong_password_cannot_connect(secured):
    with pytest.raises(OSError, match="credentials refused"):
        _client(secured.router_endpoint, {})
    creds = read_credentials(secured.credentials_file)
    wrong = dict(creds, **{boat_identity(1): "not-the-password"})
    with pytest.raises(OSError):
        _client(secured.router_endpoint, client_settings(secured.cfg.zenoh.security, boat_identity(1), wrong))
    assert secured.open(identity=boat_identity(1)).pubsub.session is not None  # the right one does


def test_the_generated_credentials_are_private_and_removed_on_close():
    factory = DataPlaneFactory(from_dict(DataPlaneConfig, {"transport": "zenoh"}))
    assert factory.router_endpoint is not None  # the router, and its credentials, start on first use
    path = factory.credentials_file
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert len(read_credentials(path)) == 3 + 255 and len(set(read_credentials(path).values())) == 258
    factory.close()
    assert not os.path.exists(path)


def test_a_boat_may_publish_only_on_its_own_keys_and_never_the_clock(secured):
    boat1 = secured.open(identity=boat_identity(1)).pubsub
    sim = secured.open().pubsub  # the simulation's session reads everything
    heard = sim.subscribe("usv/f/**")
    coordinator = secured.open(identity=COORDINATOR).pubsub
    forged = {k: boat1.publisher(k) for k in ("usv/f/2/state", "usv/f/2/detections", "usv/f/clock/go",
                                              "usv/f/clock/ack/0", "usv/f/sim/truth")}
    own = boat1.publisher("usv/f/1/state")
    go = coordinator.publisher("usv/f/clock/go")
    assert own.wait_matched(WAIT_S) and go.wait_matched(WAIT_S)
    for k, pub in forged.items():
        pub.put(_state(2) if "/2/" in k else b"{}")
    go.put(b'{"k": 0}')
    own.put(_state(1))  # the sentinel: what boat 1 sent before it has arrived when it has
    keys = []
    # The coordinator's `go` comes from another session, unordered with boat 1's samples:
    # wait for both boat 1's sentinel and the `go`.
    while not {"usv/f/1/state", "usv/f/clock/go"} <= set(keys):
        got = collect(heard, 1)
        assert got, f"boat 1's own state or the coordinator's go never arrived; heard {keys}"
        keys += [s.key for s in got]
    assert sorted(keys) == ["usv/f/1/state", "usv/f/clock/go"]


def test_ground_truth_and_the_clock_reach_only_the_simulation(secured):
    sim_pub = secured.open().pubsub
    truth_pub, state_pub = sim_pub.publisher("usv/f/sim/truth"), sim_pub.publisher("usv/f/2/state")
    readers = {who: secured.open(identity=who).pubsub for who in (boat_identity(1), STATION)}
    subs = {who: (p.subscribe("usv/f/sim/truth"), p.subscribe("usv/f/*/state")) for who, p in readers.items()}
    sim_truth = secured.open().pubsub.subscribe("usv/f/sim/truth")
    assert state_pub.wait_matched(WAIT_S) and truth_pub.wait_matched(WAIT_S)
    truth = codec.encode(codec.TruthBatch(0, codec.np.zeros(0, codec.np.uint16), codec.np.zeros((0, 2)),
                                          codec.np.zeros((0, 2))), 0)
    truth_pub.put(truth)
    state_pub.put(_state(2))
    assert [s.payload for s in collect(sim_truth, 1)] == [truth]
    for who, (truth_sub, state_sub) in subs.items():
        assert len(collect(state_sub, 1)) == 1, who  # the sentinel, sent after the truth
        assert truth_sub.poll() == [], who


def test_a_secured_deployment_still_flows_between_its_own_sessions(secured):
    """Boat sessions hear each other's state, and publishers see their subscribers."""
    a, b = secured.open(identity=boat_identity(1)), secured.open(identity=boat_identity(2))
    sub = b.subscribe("state")
    pub = a.publisher("state", 1)
    assert pub.wait_matched(WAIT_S)
    pub.put(codec.NeighbourState(1, 0, 1.0, 2.0, 0.0, 0.0, 0.0))
    assert [m.sysid for m in collect(sub, 1)] == [1]


def test_tls_with_the_right_ca_connects_and_a_wrong_ca_or_plain_tcp_is_refused(pki):
    factory = DataPlaneFactory(_tls_plane(pki, mtls=False, auth="off"))
    try:
        endpoint = factory.router_endpoint
        assert endpoint.startswith("tls/127.0.0.1:")
        a, b = factory.open(), factory.open()
        sub = b.subscribe("state")
        pub = a.publisher("state", 1)
        assert pub.wait_matched(WAIT_S)
        pub.put(codec.NeighbourState(1, 0, 1.0, 2.0, 0.0, 0.0, 0.0))
        assert len(collect(sub, 1)) == 1
        stranger_ca = {"transport/link/tls/root_ca_certificate": f'"{pki["stranger"].ca_file}"'}
        with pytest.raises(OSError):
            _client(endpoint, stranger_ca)
        with pytest.raises(OSError):
            _client(endpoint.replace("tls/", "tcp/"), {})
    finally:
        factory.close()


def test_mtls_refuses_a_client_without_a_certificate_or_with_a_strangers(pki):
    factory = DataPlaneFactory(_tls_plane(pki, mtls=True))
    try:
        endpoint = factory.router_endpoint
        sec = factory.cfg.zenoh.security
        creds = read_credentials(factory.credentials_file)
        no_cert = client_settings(from_dict(type(sec), {"auth": "off", "access_control": False,
                                                        "tls": {"root_ca_certificate": pki["ca"].ca_file}}),
                                  "sim", None)
        no_cert.update(client_settings(sec, boat_identity(1), creds))  # right password, no certificate
        no_cert = {k: v for k, v in no_cert.items() if "connect_" not in k}
        with pytest.raises(OSError):
            _client(endpoint, no_cert)
        cert, key = pki["stranger_boat"]
        strangers = dict(client_settings(sec, boat_identity(1), creds),
                         **{"transport/link/tls/connect_certificate": f'"{cert}"',
                            "transport/link/tls/connect_private_key": f'"{key}"'})
        with pytest.raises(OSError):
            _client(endpoint, strangers)
        cert, key = pki["boat"]
        own = dict(client_settings(sec, boat_identity(1), creds),
                   **{"transport/link/tls/connect_certificate": f'"{cert}"',
                      "transport/link/tls/connect_private_key": f'"{key}"'})
        _client(endpoint, own).close()  # a certificate of the fleet's CA and the password: in
    finally:
        factory.close()


@pytest.mark.parametrize("zenoh, message", [
    ({"router_listen": "tls/127.0.0.1:0"}, "needs security.tls"),
    ({"security": {"tls": {"root_ca_certificate": "/nonexistent/ca.pem"}}}, "no such file '/nonexistent/ca.pem'"),
    ({"security": {"auth": "off"}}, "access_control names users"),
    ({"security": {"auth": "file"}}, "auth: file needs credentials_file"),
    ({"security": {"auth": "sometimes"}}, "security.auth: must be one of"),
])
def test_bad_security_config_names_the_field(zenoh, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")) as exc:
        from_dict(DataPlaneConfig, {"transport": "zenoh", "zenoh": zenoh}, source="s.yaml", path="dataplane")
    assert str(exc.value).startswith("s.yaml: dataplane.zenoh")


def test_tls_config_with_plain_endpoints_is_refused(pki):
    cert, key = pki["router"]
    with pytest.raises(ConfigError, match="in the clear"):
        from_dict(DataPlaneConfig, {"zenoh": {"security": {"tls": {"root_ca_certificate": pki["ca"].ca_file,
                                                                   "certificate": cert, "private_key": key}}}})
