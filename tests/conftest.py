"""Fixtures shared by the test packages: a Zenoh router, sessions of both PubSub kinds."""

from __future__ import annotations

import pytest

from bridge.pubsub import InProcessBus
from bridge.zenoh_pubsub import EmbeddedRouter, ZenohPubSub


@pytest.fixture(scope="session")
def zenoh_router():
    router = EmbeddedRouter("tcp/127.0.0.1:0")
    yield router
    router.close()


@pytest.fixture(params=["inprocess", "zenoh"])
def open_session(request):
    """A function opening sessions that all share one medium (a bus, or the router)."""
    opened = []
    if request.param == "inprocess":
        bus = InProcessBus()

        def _open():
            opened.append(bus.session())
            return opened[-1]
    else:
        router = request.getfixturevalue("zenoh_router")

        def _open():
            opened.append(ZenohPubSub([router.endpoint]))
            return opened[-1]
    _open.kind = request.param
    yield _open
    for s in opened:
        s.close()


