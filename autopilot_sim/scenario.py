"""Configuration of a simulated fleet (the `fleet:` section of a scenario YAML)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from autopilot_sim.boat_models import model_class
from autopilot_sim.hull import HULL_PRESETS, HullParams
from autopilot_sim.params import check_initial_params
from bridge.config import bounds

HullPreset = Literal["motorboat", "motorboat-skid", "workboat", "heavy_usv"]


@dataclass(frozen=True)
class GpsConfig:
    """GPS-like position estimate: first-order Gauss-Markov error, refreshed at `rate_hz`."""

    noise_sigma_m: float = field(default=0.3, metadata=bounds(ge=0))
    velocity_sigma_mps: float = field(default=0.05, metadata=bounds(ge=0))
    correlation_s: float = field(default=30.0, metadata=bounds(gt=0))
    rate_hz: float = field(default=5.0, metadata=bounds(gt=0, le=50))


@dataclass(frozen=True)
class EnvironmentConfig:
    """Uniform water current and wind over the area, NED, m/s."""

    current_north_mps: float = 0.0
    current_east_mps: float = 0.0
    wind_north_mps: float = 0.0
    wind_east_mps: float = 0.0


@dataclass(frozen=True)
class BoatConfig:
    """One simulated boat. Start position is in the fleet frame (metres from the origin)."""

    north_m: float = 0.0
    east_m: float = 0.0
    heading_deg: float = 0.0
    #: The boat model (`autopilot_sim.boat_models`): `motorboat` (rudder) or `motorboat-skid`.
    model: str = "motorboat"
    #: Hull parameters by preset name; unset: the model's own (preset of the model's name).
    hull_preset: HullPreset | None = None
    hull: HullParams | None = None
    #: Seconds after boot until the position estimate is ready (ardurover SITL: about 40).
    position_ready_s: float = field(default=0.0, metadata=bounds(ge=0))
    #: 64 hex digits: a MAVLink 2 signing key set at boot ("" = signing off).
    signing_key_hex: str = ""
    #: Initial parameter values by ArduPilot name (either release's spelling), each within
    #: its range (`autopilot_sim.params.PARAM_BOUNDS`), as a PARAM_SET would need.
    params: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        model_class(self.model)
        check_initial_params(self.params)
        if self.signing_key_hex:
            try:
                key = bytes.fromhex(self.signing_key_hex)
            except ValueError:
                raise ValueError("signing_key_hex must be hexadecimal") from None
            if len(key) != 32:
                raise ValueError(f"signing_key_hex must be 64 hex digits, got {len(self.signing_key_hex)}")

    def hull_params(self) -> HullParams:
        if self.hull is not None:
            return self.hull
        return HULL_PRESETS[self.hull_preset or self.model]


@dataclass(frozen=True)
class FleetConfig:
    """The simulated boats and their shared frame. With `boats` empty, `count` default boats
    start on a line east of the origin, `spacing_m` apart."""

    origin_lat_deg: float = field(default=-35.363261, metadata=bounds(gt=-90, lt=90))
    origin_lon_deg: float = field(default=149.165230, metadata=bounds(ge=-180, le=180))
    origin_alt_m: float = 584.0
    count: int = field(default=1, metadata=bounds(ge=0, le=5000))
    spacing_m: float = field(default=10.0, metadata=bounds(gt=0, le=10_000))
    boats: tuple[BoatConfig, ...] = ()
    loop_rate_hz: int = field(default=50, metadata=bounds(ge=10, le=400))
    param_spelling: Literal["4.6", "4.7"] = "4.6"
    gps: GpsConfig = GpsConfig()
    environment: EnvironmentConfig = EnvironmentConfig()
    #: Unix time of sim time 0 in lock-step runs (SYSTEM_TIME, signing clock): 2015 to 2100,
    #: within the signing clock (48 bits of 10 us from 2015) and the tlog stamps.
    epoch_unix_s: float = field(default=1798761600.0, metadata=bounds(ge=1420070400, le=4102444800))
    #: Initial parameter values of every boat (a boat's own `params` win), bounded as theirs.
    params: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_initial_params(self.params)

    @property
    def tick_us(self) -> int:
        """The length of one loop tick in sim microseconds (whole: ticks add up exactly)."""
        return 1_000_000 // self.loop_rate_hz

    def resolved_boats(self) -> tuple[BoatConfig, ...]:
        if self.boats:
            return self.boats
        return tuple(BoatConfig(east_m=i * self.spacing_m) for i in range(self.count))
