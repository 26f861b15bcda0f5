"""ArduPilot Rover mode numbers (`Rover/mode.h`; pymavlink's `mode_mapping_rover`)."""

from __future__ import annotations

from enum import IntEnum


class RoverMode(IntEnum):
    MANUAL = 0
    ACRO = 1
    STEERING = 3
    HOLD = 4
    LOITER = 5
    FOLLOW = 6
    SIMPLE = 7
    DOCK = 8
    CIRCLE = 9
    AUTO = 10
    RTL = 11
    SMART_RTL = 12
    GUIDED = 15
    INITIALISING = 16


#: Modes a simulated boat flies; the others exist in Rover but are refused here.
SUPPORTED_MODES = frozenset({RoverMode.MANUAL, RoverMode.HOLD, RoverMode.LOITER,
                             RoverMode.AUTO, RoverMode.RTL, RoverMode.GUIDED})
#: Modes that need a position estimate to enter (`Mode::requires_position`).
POSITION_MODES = frozenset({RoverMode.LOITER, RoverMode.AUTO, RoverMode.RTL, RoverMode.GUIDED})
#: Autonomous modes: HEARTBEAT base_mode carries GUIDED_ENABLED (`is_autopilot_mode`).
AUTOPILOT_MODES = frozenset({RoverMode.LOITER, RoverMode.AUTO, RoverMode.RTL,
                             RoverMode.GUIDED, RoverMode.SMART_RTL})
#: Modes in which a pilot's sticks are read (`has_manual_input`).
MANUAL_INPUT_MODES = frozenset({RoverMode.MANUAL, RoverMode.ACRO, RoverMode.STEERING})
