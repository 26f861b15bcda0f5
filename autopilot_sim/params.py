"""ArduPilot Rover parameters a simulated boat serves over the MAVLink parameter protocol.

Names are ArduPilot's. Two releases spell some differently (4.6 `SYSID_THISMAV`, `SYSID_MYGCS`,
`SRn_*`; 4.7 `MAV_SYSID`, `MAV_GCS_SYSID`, `MAV{n+1}_*`); a boat lists the spelling of the
release it emulates (`spelling`) and accepts both on read and set. `ARMING_CHECK` has no
alias: 4.7's `ARMING_SKIPCHK` has the opposite meaning.

Every parameter has a type and a range (`PARAM_BOUNDS`); PARAM_SET and a scenario's initial
values outside it are refused (docs/autopilot.md, "Parameter bounds").
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot_sim import battery, servo
from autopilot_sim.boat_models.base import SIM_PARAMS

Spelling = Literal["4.6", "4.7"]
_FLOAT32 = struct.Struct("<f")

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32

#: Stream groups of ArduPilot's `SRn_`/`MAVn_` stream-rate parameters (Hz), Rover's defaults.
STREAM_GROUPS = ("RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION", "EXTRA1",
                 "EXTRA2", "EXTRA3", "PARAMS", "ADSB")
STREAM_DEFAULT_HZ = {g: 1.0 for g in STREAM_GROUPS} | {"PARAMS": 10.0, "ADSB": 0.0}
#: Channels with stream-rate parameters (SR0..SR3).
STREAM_CHANNELS = 4
#: Highest stream rate (Hz), the `SRn_*` range's top; REQUEST_DATA_STREAM is held to it too.
STREAM_RATE_MAX_HZ = 50


@dataclass(frozen=True)
class ParamBounds:
    """A parameter's MAVLink type and the closed range of values a set may store.

    Ranges are ArduPilot's `@Range` (or the span of its `@Values`) from the parameter docs in
    its sources; `SIM_*` parameters are this simulator's own, bounded to physical hulls.
    """

    mav_type: int
    min_value: float
    max_value: float

    def stored(self, value: float) -> float:
        """The value a set stores; for integer types truncated after adding 0.01 away from
        zero, as `AP_Param::set_float` does (40.6 is 40, 40.995 is 41)."""
        return float(value) if self.mav_type == REAL32 else float(int(value + math.copysign(0.01, value)))

    def refusal(self, value: float) -> str | None:
        """None if `value` may be set, else why not. The bounds are compared as float32, the
        type PARAM_SET carries, so a bound sent over MAVLink (0.01 -> 0.0099999998) is in."""
        if not math.isfinite(value):
            return f"{value} is not a finite number"
        lo, hi = _as_float32(self.min_value), _as_float32(self.max_value)
        if not min(lo, self.min_value) <= self.stored(value) <= max(hi, self.max_value):
            return f"{_text(value)} outside {self.range_text()}"
        return None


    def range_text(self) -> str:
        return f"{_text(self.min_value)}..{_text(self.max_value)}"


def _text(value: float) -> str:
    """A value as a short text: integers in full, others in 6 significant digits."""
    return str(int(value)) if float(value).is_integer() and abs(value) < 1e9 else f"{value:g}"


def _as_float32(value: float) -> float:
    return _FLOAT32.unpack(_FLOAT32.pack(value))[0]


def _b(mav_type: int, lo: float, hi: float) -> ParamBounds:
    return ParamBounds(mav_type, lo, hi)


#: Canonical (4.6) name -> (bounds, 4.7 alias). Sources: Rover/Parameters.cpp (SYSID_*, FRAME_*,
#: CRUISE_*, RTL_SPEED, MIS_DONE_BEHAVE, FS_*), AR_WPNav (WP_SPEED, WP_RADIUS), Rover mode
#: parameters (LOIT_RADIUS), AP_Arming (ARMING_CHECK: a bitmask, bounded to what a float32
#: carries exactly), APM_Control/AR_AttitudeControl.cpp (ATC_*), GCS_MAVLink stream rates
#: (SRn_*: 0..50 Hz). GUID_TIMEOUT has Copter's @Range (Rover has no such parameter).
#: SIM_* (this simulator's): speeds up to 30 m/s (planing craft), accelerations up to 20 m/s^2,
#: time constants 0.01..10 s, turn rates 1..360 deg/s, turn radius up to 500 m, ratios 0..1,
#: GPS noise up to 100 m (1 sigma) and 0.1..50 Hz (GpsConfig.rate_hz's ceiling).
PARAM_BOUNDS: dict[str, tuple[ParamBounds, str]] = {
    "SYSID_THISMAV": (_b(INT16, 1, 255), "MAV_SYSID"),
    "SYSID_MYGCS": (_b(INT16, 1, 255), "MAV_GCS_SYSID"),
    "FRAME_CLASS": (_b(INT8, 0, 3), ""),
    "FRAME_TYPE": (_b(INT8, 0, 6), ""),
    "CRUISE_SPEED": (_b(REAL32, 0, 100), ""),
    "CRUISE_THROTTLE": (_b(INT8, 0, 100), ""),
    "WP_SPEED": (_b(REAL32, 0, 100), ""),
    "WP_RADIUS": (_b(REAL32, 0, 100), ""),
    "LOIT_RADIUS": (_b(REAL32, 0, 20), ""),
    "RTL_SPEED": (_b(REAL32, 0, 100), ""),
    "GUID_TIMEOUT": (_b(REAL32, 0.1, 5), ""),
    "MIS_DONE_BEHAVE": (_b(INT8, 0, 3), ""),
    "ARMING_CHECK": (_b(INT32, 0, 2**24 - 1), ""),
    "FS_ACTION": (_b(INT8, 0, 5), ""),
    "FS_TIMEOUT": (_b(REAL32, 1, 100), ""),
    "FS_GCS_ENABLE": (_b(INT8, 0, 2), ""),
    "FS_GCS_TIMEOUT": (_b(REAL32, 2, 120), ""),
    "FS_OPTIONS": (_b(INT32, 0, 1), ""),
    "FS_THR_ENABLE": (_b(INT8, 0, 2), ""),
    "FS_EKF_ACTION": (_b(INT8, 0, 1), ""),
    "FS_EKF_THRESH": (_b(REAL32, 0, 1), ""),
    "ATC_STR_ANG_P": (_b(REAL32, 1, 10), ""),
    "ATC_STR_RAT_MAX": (_b(REAL32, 0, 1000), ""),
    "ATC_STR_ACC_MAX": (_b(REAL32, 0, 1000), ""),
    "ATC_STR_RAT_FF": (_b(REAL32, 0, 3), ""),
    "ATC_ACCEL_MAX": (_b(REAL32, 0, 10), ""),
    "ATC_DECEL_MAX": (_b(REAL32, 0, 10), ""),
    "ATC_SPEED_P": (_b(REAL32, 0.01, 2), ""),
    "ATC_SPEED_I": (_b(REAL32, 0, 2), ""),
} | {
    f"SR{ch}_{group}": (_b(INT16, 0, STREAM_RATE_MAX_HZ), f"MAV{ch + 1}_{group}")
    for ch in range(STREAM_CHANNELS) for group in STREAM_GROUPS
} | {
    # AP_BattMonitor (first instance) and the simulated pack (autopilot_sim.battery)
    "BATT_MONITOR": (_b(INT8, 0, 33), ""),
    "BATT_CAPACITY": (_b(INT32, 0, 1_000_000), ""),
    "BATT_LOW_VOLT": (_b(REAL32, 0, 100), ""),
    "BATT_CRT_VOLT": (_b(REAL32, 0, 100), ""),
    "BATT_LOW_MAH": (_b(REAL32, 0, 1_000_000), ""),
    "BATT_CRT_MAH": (_b(REAL32, 0, 1_000_000), ""),
    "BATT_LOW_TIMER": (_b(INT8, 0, 120), ""),
    "BATT_FS_LOW_ACT": (_b(INT8, 0, 7), ""),
    "BATT_FS_CRT_ACT": (_b(INT8, 0, 7), ""),
    "BATT_FS_VOLTSRC": (_b(INT8, 0, 1), ""),
    # held to what BATTERY_STATUS carries: mV in uint16, cA in int16
    "SIM_BATT_VOLTAGE": (_b(REAL32, 0, 60), ""),
    "SIM_BATT_AMP_MAX": (_b(REAL32, 0, 300), ""),
    "SIM_BATT_RES": (_b(REAL32, 0, 10), ""),
} | {
    # SRV_Channel: function (@Values -1..188), PWM limits (@Range 800..2200), reversed
    name: bounds for n in range(1, servo.SERVO_OUTPUTS + 1) for name, bounds in (
        (f"SERVO{n}_FUNCTION", (_b(INT16, -1, 188), "")), (f"SERVO{n}_MIN", (_b(INT16, 800, 2200), "")),
        (f"SERVO{n}_MAX", (_b(INT16, 800, 2200), "")), (f"SERVO{n}_TRIM", (_b(INT16, 800, 2200), "")),
        (f"SERVO{n}_REVERSED", (_b(INT8, 0, 1), "")))
} | {
    name: (_b(REAL32, lo, hi), "") for name, (_, lo, hi) in SIM_PARAMS.items()
} | {
    "SIM_GPS_NOISE": (_b(REAL32, 0, 100), ""),
    "SIM_GPS_HZ": (_b(REAL32, 0.1, 50), ""),
}
_BOUNDS_BY_NAME = {n: b for name, (b, alias) in PARAM_BOUNDS.items() for n in (name, alias) if n}


def param_bounds(name: str) -> ParamBounds | None:
    """Bounds of a parameter by either release's spelling; None if there is no such one."""
    return _BOUNDS_BY_NAME.get(name)


def check_initial_params(params: dict[str, float]) -> None:
    """Raise ValueError naming the first parameter that is unknown or out of its range."""
    for name, value in params.items():
        b = param_bounds(name)
        if b is None:
            raise ValueError(f"params.{name}: unknown ArduPilot parameter")
        if b.refusal(value) is not None:
            raise ValueError(f"params.{name}: must be within {b.range_text()}, got {value!r}")


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    bounds: ParamBounds
    alias: str = ""

    @property
    def mav_type(self) -> int:
        return self.bounds.mav_type


@functools.lru_cache(maxsize=4096)
def _spec(name: str, default: float) -> ParamSpec:
    """One parameter's spec; boats with the same default share it, and its float, which a
    table's lists then hold without a copy (memory per boat)."""
    bounds, alias = PARAM_BOUNDS[name]
    return ParamSpec(name, float(default), bounds, alias)


def _base_defaults(sysid: int) -> dict[str, float]:
    defaults = {
        "SYSID_THISMAV": sysid, "SYSID_MYGCS": 255, "FRAME_CLASS": 2, "FRAME_TYPE": 0,
        "CRUISE_SPEED": 2.0, "CRUISE_THROTTLE": 50, "WP_SPEED": 5.0, "WP_RADIUS": 2.0,
        "LOIT_RADIUS": 2.0, "RTL_SPEED": 0.0, "GUID_TIMEOUT": 3.0, "MIS_DONE_BEHAVE": 0,
        "ARMING_CHECK": 1, "FS_ACTION": 2, "FS_TIMEOUT": 1.5, "FS_GCS_ENABLE": 0,
        "FS_GCS_TIMEOUT": 5.0, "FS_OPTIONS": 0, "FS_THR_ENABLE": 0,
        "FS_EKF_ACTION": 1, "FS_EKF_THRESH": 0.8, "ATC_STR_ANG_P": 2.0,
        "ATC_STR_RAT_MAX": 120.0, "ATC_STR_ACC_MAX": 120.0, "ATC_STR_RAT_FF": 0.2,
        "ATC_ACCEL_MAX": 1.5, "ATC_DECEL_MAX": 0.0,
        "ATC_SPEED_P": 0.8, "ATC_SPEED_I": 0.3,
    }
    defaults |= _BATTERY_DEFAULTS | _SERVO_DEFAULTS
    for ch in range(STREAM_CHANNELS):
        for group in STREAM_GROUPS:
            defaults[f"SR{ch}_{group}"] = STREAM_DEFAULT_HZ[group]
    return defaults


#: AP_BattMonitor's first instance (Rover defaults; BATT_MONITOR 4 = analog voltage and
#: current, as ardurover SITL sets it) and the simulated pack (`autopilot_sim.battery`).
_BATTERY_DEFAULTS = {
    "BATT_MONITOR": 4, "BATT_CAPACITY": 3300, "BATT_LOW_VOLT": 10.5, "BATT_CRT_VOLT": 0.0,
    "BATT_LOW_MAH": 0.0, "BATT_CRT_MAH": 0.0, "BATT_LOW_TIMER": 10, "BATT_FS_LOW_ACT": 0,
    "BATT_FS_CRT_ACT": 0, "BATT_FS_VOLTSRC": 0, "SIM_BATT_VOLTAGE": battery.FULL_VOLTAGE_V,
    "SIM_BATT_AMP_MAX": battery.MAX_CURRENT_A, "SIM_BATT_RES": battery.INTERNAL_RESISTANCE_OHM,
}
#: Servo outputs (SRV_Channel): Rover's rudder-boat functions (a boat model's frame defaults
#: change them) and PWM 1100..1900 around 1500.
_SERVO_DEFAULTS = {
    name: value for n in range(1, servo.SERVO_OUTPUTS + 1) for name, value in (
        (f"SERVO{n}_FUNCTION", servo.DEFAULT_FUNCTIONS.get(n, 0)), (f"SERVO{n}_MIN", 1100),
        (f"SERVO{n}_MAX", 1900), (f"SERVO{n}_TRIM", 1500), (f"SERVO{n}_REVERSED", 0))
}


#: Boat simulation parameters (`SIM_*`) -> HullParams field, mirrored into the boat's model
#: when set (`FleetDynamics.set_param`).
SIM_HULL_PARAMS = {name: field for name, (field, _, _) in SIM_PARAMS.items()}


def build_specs(sysid: int, hull_values: dict[str, float], gps_noise_m: float,
                gps_rate_hz: float, frame_defaults: dict[str, float] | None = None) -> list[ParamSpec]:
    """The parameter list in listing order; `frame_defaults` are the boat model's own
    defaults. Defaults outside a range (a hull or GPS config beyond the SIM_* bounds) are
    listed as configured; only sets are bounded."""
    defaults = _base_defaults(sysid) | (frame_defaults or {})
    defaults |= {pname: hull_values[attr] for pname, attr in SIM_HULL_PARAMS.items()}
    defaults |= {"SIM_GPS_NOISE": gps_noise_m, "SIM_GPS_HZ": gps_rate_hz}
    return [_spec(name, value) for name, value in defaults.items()]


_POSITIONS: dict[tuple, dict[str, int]] = {}


def _positions_of(specs: list[ParamSpec]) -> dict[str, int]:
    """Where each parameter sits in a table's lists, by canonical name or alias: the same
    for every boat with the same parameter list, so one dict serves the whole fleet."""
    key = tuple((s.name, s.alias) for s in specs)
    positions = _POSITIONS.get(key)
    if positions is None:
        positions = _POSITIONS[key] = {}
        for i, s in enumerate(specs):
            positions[s.name] = i
            if s.alias:
                positions[s.alias] = i
    return positions


class ParamTable:
    """Ordered parameter values with lookup by either spelling, and each one's default: the
    spec's, or the scenario's when it sets the parameter (as a SITL defaults file does).

    Values and defaults are lists in listing order; the name lookup is shared by every table
    of the same parameter list (`_positions_of`), so a boat's parameters cost two lists of floats,
    not four dictionaries (about 4 kB a boat instead of 28)."""

    def __init__(self, specs: list[ParamSpec], spelling: Spelling = "4.6") -> None:
        self.spelling = spelling
        self._specs = specs
        self._position = _positions_of(specs)
        self._values = [float(s.default) for s in specs]
        self._defaults = list(self._values)
        #: What callers derived from the values (`derived`), until the next `set`.
        self._derived: dict | None = None

    def __len__(self) -> int:
        return len(self._specs)

    def listed_name(self, spec: ParamSpec) -> str:
        return spec.alias if (self.spelling == "4.7" and spec.alias) else spec.name

    def spec(self, name: str) -> ParamSpec | None:
        i = self._position.get(name)
        return None if i is None else self._specs[i]

    def at(self, index: int) -> ParamSpec | None:
        return self._specs[index] if 0 <= index < len(self._specs) else None

    def index_of(self, spec: ParamSpec) -> int:
        return self._position[spec.name]

    def get(self, name: str) -> float:
        """Value by canonical (4.6) name or alias; KeyError if unknown."""
        return self._values[self._position[name]]

    def set(self, name: str, value: float) -> ParamSpec | None:
        """Store `value` (rounded for integer types); None if the name is unknown. Callers
        check `spec.bounds.refusal` first where the value comes from outside."""
        i = self._position.get(name)
        if i is None:
            return None
        spec = self._specs[i]
        self._values[i] = spec.bounds.stored(value)
        self._derived = None
        return spec

    def derived(self, key: str, build: Callable[[ParamTable], object]) -> object:
        """`build(self)`, kept under `key` until a parameter is set: for a reader of many
        parameters at every message (the servo outputs' table at each SERVO_OUTPUT_RAW)."""
        if self._derived is None:
            self._derived = {}
        if key not in self._derived:
            self._derived[key] = build(self)
        return self._derived[key]

    def default(self, name: str) -> float:
        """Default by canonical name or alias; KeyError if unknown."""
        return self._defaults[self._position[name]]

    def set_default(self, name: str, value: float) -> ParamSpec | None:
        """Set `name` and make that value its default; None if the name is unknown."""
        spec = self.set(name, value)
        if spec is not None:
            i = self._position[name]
            self._defaults[i] = self._values[i]
        return spec

    def specs(self) -> list[ParamSpec]:
        return list(self._specs)
