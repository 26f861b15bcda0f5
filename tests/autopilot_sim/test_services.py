"""The routing of a boat's messages and commands to its microservices (`autopilot_sim.services`)."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.autopilot import _COMMAND_ROUTES, _ROUTED, _ROUTES, _routes
from autopilot_sim.scenario import FleetConfig
from autopilot_sim.sitl_host import SitlHost
from bridge.clock import LockstepClock


def test_each_routed_service_is_the_boat_attribute_its_route_names():
    boat = SitlHost(FleetConfig(), seed=1, clock=LockstepClock(), base_port=None).boats[0]
    for name, cls in _ROUTED:
        assert type(getattr(boat, name)) is cls, name
    assert {name for name, _ in _ROUTES.values()} | {name for name, _ in _COMMAND_ROUTES.values()} \
        == {name for name, _ in _ROUTED}


def test_legacy_mission_messages_share_their_int_twins_handlers():
    assert _ROUTES[M.MAVLINK_MSG_ID_MISSION_ITEM] == _ROUTES[M.MAVLINK_MSG_ID_MISSION_ITEM_INT]
    assert _ROUTES[M.MAVLINK_MSG_ID_MISSION_REQUEST] == _ROUTES[M.MAVLINK_MSG_ID_MISSION_REQUEST_INT]


def test_an_id_two_services_claim_is_refused():
    def handle(service, port, peer, msg):
        return None

    with pytest.raises(ValueError, match="served by both a and b"):
        _routes([("a", {1: handle}), ("b", {2: handle, 1: handle})])
