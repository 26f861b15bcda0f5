from __future__ import annotations

import dataclasses

import pytest

from autopilot_sim.scenario import FleetConfig, GpsConfig
from autopilot_sim.sitl_host import SitlHost
from bridge.clock import LockstepClock
from tests.mavclient import MavClient


@dataclasses.dataclass
class Rig:
    host: SitlHost
    client: MavClient

    def port_of(self, i: int) -> int:
        return int(self.host.endpoints[i][1].rsplit(":", 1)[1])


def make_host(count: int = 1, boats=(), gps_sigma_m: float = 0.0, out=None, gps_velocity_sigma_mps: float = 0.0,
              **fleet) -> SitlHost:
    cfg = FleetConfig(count=count, boats=tuple(boats), gps=GpsConfig(noise_sigma_m=gps_sigma_m,
                                                                     velocity_sigma_mps=gps_velocity_sigma_mps), **fleet)
    return SitlHost(cfg, seed=1, clock=LockstepClock(), base_port=0, out=out)


@pytest.fixture(params=["tcp", "udp"])
def rig(request):
    """One boat and one pymavlink client, over the boat's TCP port or the shared UDP link."""
    if request.param == "tcp":
        host = make_host()
        client = MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1]))
    else:
        client = MavClient.udp_listen()
        host = make_host(out=f"udpout:127.0.0.1:{client.port}")
        client.peer = ("127.0.0.1", host.out_link.transport.local_address[1])
    yield Rig(host, client)
    client.close()
    host.close()


@pytest.fixture
def tcp_rig():
    host = make_host()
    client = MavClient.tcp(int(host.endpoints[0][1].rsplit(":", 1)[1]))
    yield Rig(host, client)
    client.close()
    host.close()

