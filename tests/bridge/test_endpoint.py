import pytest
from hypothesis import given
from hypothesis import strategies as st

from bridge.endpoint import Endpoint, EndpointError, parse_endpoint


@pytest.mark.parametrize("text,expected", [
    ("udpin://0.0.0.0:14550", Endpoint("udp_listen", "0.0.0.0", 14550)),
    ("udp://:14540", Endpoint("udp_listen", "0.0.0.0", 14540)),
    ("udpin:127.0.0.1:14550", Endpoint("udp_listen", "127.0.0.1", 14550)),
    ("udp:127.0.0.1:14550", Endpoint("udp_listen", "127.0.0.1", 14550)),
    ("udpout://127.0.0.1:14551", Endpoint("udp_out", "127.0.0.1", 14551)),
    ("udpout:localhost:14551", Endpoint("udp_out", "localhost", 14551)),
    ("tcp:127.0.0.1:5760", Endpoint("tcp_client", "127.0.0.1", 5760)),
    ("tcpout://127.0.0.1:5762", Endpoint("tcp_client", "127.0.0.1", 5762)),
    ("tcp://127.0.0.1:5763", Endpoint("tcp_client", "127.0.0.1", 5763)),
    ("tcpin://0.0.0.0:5760", Endpoint("tcp_server", "0.0.0.0", 5760)),
    ("tcpin:127.0.0.1:0", Endpoint("tcp_server", "127.0.0.1", 0)),
    ("serial:///dev/ttyUSB0:57600", Endpoint("serial", device="/dev/ttyUSB0", baud=57600)),
    ("/dev/ttyACM0,115200", Endpoint("serial", device="/dev/ttyACM0", baud=115200)),
    ("/dev/ttyAMA0", Endpoint("serial", device="/dev/ttyAMA0", baud=57600)),
    ("udpin://[::1]:14550", Endpoint("udp_listen", "::1", 14550)),
])
def test_accepted_spellings(text, expected):
    assert parse_endpoint(text) == expected


@pytest.mark.parametrize("text,why", [
    ("", "empty"),
    ("foo://1.2.3.4:5", "unknown scheme 'foo'"),
    ("udpout://127.0.0.1:0", "needs a port"),
    ("tcp://:5760", "needs a host"),
    ("udpin://0.0.0.0:99999", "out of range"),
    ("udpin://0.0.0.0:abc", "not a number"),
    ("127.0.0.1", "no scheme"),
])
def test_rejected_with_reason(text, why):
    with pytest.raises(EndpointError, match=why):
        parse_endpoint(text)


def test_a_huge_endpoint_is_quoted_short():
    """A hostile scenario's megabyte of endpoint text must not become a megabyte of error."""
    with pytest.raises(EndpointError, match="no scheme") as err:
        parse_endpoint("x" * 100_000)
    assert len(str(err.value)) < 400 and "(100000 characters)" in str(err.value)


@given(st.sampled_from(["udp_listen", "udp_out", "tcp_client", "tcp_server"]),
       st.sampled_from(["127.0.0.1", "10.1.2.3", "localhost", "::1"]), st.integers(1, 65535))
def test_url_round_trips(kind, host, port):
    ep = Endpoint(kind, host, port)
    url = ep.url() if ":" not in host else ep.url().replace(f"//{host}:", f"//[{host}]:")
    assert parse_endpoint(url) == ep
