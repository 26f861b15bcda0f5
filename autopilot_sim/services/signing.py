"""MAVLink 2 message signing of one boat: its key, the check of what it receives, and
SETUP_SIGNING, as ArduPilot's `GCS_Signing.cpp`.

A boat with a key signs every frame it sends and accepts only frames signed with that key
(RADIO_STATUS and RADIO excepted, as ArduPilot), stamped no older than its stream's last and no more than
1 h ahead of the boat's own signing clock (`SignatureVerifier`). The key is kept in storage: a
reboot keeps it.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot_sim.port import Port
from autopilot_sim.services.vehicle import Service, Vehicle
from bridge.mavlink_codec import (
    SIGNING_FUTURE_WINDOW,
    Frame,
    SignatureVerifier,
    SigningKey,
    signing_timestamp_from_unix,
)
from bridge.transport import PeerId

#: Unsigned messages a signing boat still accepts (ArduPilot's `accept_list`: a radio's own
#: status reports, which the radio cannot sign).
UNSIGNED_ALLOWED = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS, M.MAVLINK_MSG_ID_RADIO})


class Signing(Service):
    """The key (None: signing off) and the verifier of incoming signatures."""

    def __init__(self, vehicle: Vehicle) -> None:
        super().__init__(vehicle)
        self.key: SigningKey | None = None
        self.verifier: SignatureVerifier | None = None

    def clock(self) -> int:
        """The boat's signing clock: sim time as MAVLink signing timestamps (10 us since
        2015), from the scenario's epoch."""
        v = self._vehicle
        return signing_timestamp_from_unix(v.epoch_unix_s + v.now_us / 1e6)

    def accepts(self, port: Port, frame: Frame) -> bool:
        """Whether `frame`, received on `port` while signing is on, passes the signature
        check; a refusal is counted on the boat and on the link."""
        verifier = self.verifier
        assert verifier is not None
        counters = self._vehicle.counters
        if not frame.signed:
            if frame.msgid in UNSIGNED_ALLOWED:
                return True
            counters.unsigned_rejected += 1
            port.link.counters.unsigned_rejected += 1
            return False
        verifier.timestamp = max(verifier.timestamp, self.clock())
        if verifier.check(frame.raw, frame.sysid, frame.compid) is not None:
            counters.signature_failures += 1
            port.link.counters.signature_failures += 1
            return False
        return True

    def set_key(self, secret: bytes, initial_timestamp: int) -> None:
        """Install `secret` on every port; an all-zero key with a zero timestamp turns
        signing off (`load_signing_key`: a zero key with a stamp is a key like any other,
        as in ArduPilot). The outgoing stamps start at `initial_timestamp`, held between the
        boat's signing clock and 1 h ahead of it; the verifier runs on the boat's clock alone,
        so a far-future initial stamp cannot make every client's stream look stale."""
        if secret == bytes(32) and initial_timestamp == 0:
            self.key = self.verifier = None
        else:
            clock = self.clock()
            ts = min(max(initial_timestamp, clock), clock + SIGNING_FUTURE_WINDOW)
            self.key = SigningKey(secret, 0, ts)
            self.verifier = SignatureVerifier(secret, clock)
        for port in self._vehicle.ports:
            if self.key is not None:
                port.encoder.signing = SigningKey(self.key.secret, port.channel, self.key.timestamp)
            else:
                port.encoder.signing = None

    def _on_setup_signing(self, port: Port, peer: PeerId, msg: Any) -> None:
        """Once signing is on, accepted only signed with the current key (the signature check
        ran in `RoverAutopilot.receive`). While it is off the message is unauthenticated, so
        it is accepted only from a disarmed boat: a stranger cannot lock the owner out of a
        boat under way. An all-zero key with a zero timestamp turns signing off."""
        if self.verifier is None and self._vehicle.armed:
            self._vehicle.send_text(M.MAV_SEVERITY_WARNING, "Signing setup refused: unsigned while armed")
            return
        self.set_key(bytes(msg.secret_key), msg.initial_timestamp)

    HANDLERS = {M.MAVLINK_MSG_ID_SETUP_SIGNING: _on_setup_signing}
