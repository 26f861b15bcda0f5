"""Servo outputs as ArduPilot's `SRV_Channels` map them: each output n has a function
(`SERVOn_FUNCTION`) and a PWM range (`SERVOn_MIN`, `SERVOn_TRIM`, `SERVOn_MAX`, `SERVOn_REVERSED`).

A boat model provides normalised actuator values by function (`ServoFunction` -> [-1, 1]);
this module turns them into the 16 PWM values of SERVO_OUTPUT_RAW. For the angle-like outputs
Rover uses for steering and throttle, pwm = trim + v * (max - trim) for v >= 0 and
trim + v * (trim - min) below, v negated when reversed. An output whose function the model
does not provide, or function 0 (Disabled), is not driven and reads 0, as on a vehicle,
unless DO_SET_SERVO set it (an output whose function leaves it free: `SETTABLE_FUNCTIONS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

SERVO_OUTPUTS = 16
#: Rover's defaults: SERVO1 steering, SERVO3 throttle.
DEFAULT_FUNCTIONS = {1: 26, 3: 70}
#: Functions that leave an output to DO_SET_SERVO (`AP_ServoRelayEvents::do_set_servo`):
#: none, manual, sprayer pump and spinner, gripper, RC pass-through 1..16.
SETTABLE_FUNCTIONS = frozenset({0, 1, 22, 23, 28, *range(51, 67)})


class ServoFunction(IntEnum):
    """`SRV_Channel::Aux_servo_function_t` values a rover or boat uses."""

    DISABLED = 0
    GROUND_STEERING = 26
    THROTTLE = 70
    THROTTLE_LEFT = 73
    THROTTLE_RIGHT = 74


#: Each output's number and parameter names (FUNCTION, REVERSED, MIN, TRIM, MAX), spelled once.
_OUTPUT_PARAMS = tuple((n, *(f"SERVO{n}_{p}" for p in ("FUNCTION", "REVERSED", "MIN", "TRIM", "MAX")))
                       for n in range(1, SERVO_OUTPUTS + 1))


def pwm_outputs(params, actuators: dict[int, float], set_pwm: dict[int, int] | None = None) -> list[int]:
    """PWM (us) of outputs 1..16 from `actuators` (function -> value in [-1, 1]), and from
    `set_pwm` (output -> PWM, DO_SET_SERVO's) for outputs whose function leaves them free.
    The outputs' parameters are read once per change of any parameter (`output_table`)."""
    out = []
    for n, function, reversed_, lo, trim, hi in params.derived("servo_outputs", output_table):
        value = actuators.get(function)
        if value is None:
            out.append(set_pwm.get(n, 0) if set_pwm and function in SETTABLE_FUNCTIONS else 0)
            continue
        v = max(-1.0, min(1.0, float(value)))
        if reversed_:
            v = -v
        out.append(int(round(trim + v * ((hi - trim) if v >= 0 else (trim - lo)))))
    return out


def output_table(params) -> tuple[tuple[int, int, float, float, float, float], ...]:
    """(output, function, reversed, min, trim, max) of outputs 1..16, from `SERVOn_*`."""
    get = params.get
    return tuple((n, int(get(function_p)), get(reversed_p), get(min_p), get(trim_p), get(max_p))
                 for n, function_p, reversed_p, min_p, trim_p, max_p in _OUTPUT_PARAMS)


@dataclass
class RepeatServo:
    """MAV_CMD_DO_REPEAT_SERVO as `AP_ServoRelayEvents` runs it: an output toggles between
    `pwm` and its trim every half cycle, `half_cycles` times (twice the cycles asked; a
    negative count toggles for ever), the first toggle (to `pwm`) once half a cycle has
    passed since sim time 0 (its start time begins at 0)."""

    output: int
    pwm: int
    half_cycles: int
    half_period_us: int
    last_us: int = 0

    def due_us(self) -> int | None:
        """When the next toggle is due; None once the repeats are done."""
        return None if self.half_cycles == 0 else self.last_us + self.half_period_us

    def step(self, now_us: int, trim_pwm: int) -> int | None:
        """The PWM to set at `now_us` (None: nothing due), as `update_events`: odd half
        cycles go to the trim, even ones to `pwm`; a negative count flips its lowest bit."""
        due = self.due_us()
        if due is None or now_us < due:
            return None
        self.last_us = now_us
        value = trim_pwm if self.half_cycles & 1 else self.pwm
        self.half_cycles = self.half_cycles - 1 if self.half_cycles > 0 else self.half_cycles ^ 1
        return value
