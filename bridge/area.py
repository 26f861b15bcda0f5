"""The operating area, shared by the world (targets stay in it) and the planner (patterns
sweep it): a rectangle in the fleet's north-east frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bridge.config import bounds

#: How far the area may reach from the fleet's origin (m): the local tangent plane's reach.
MAX_EXTENT_M = 200_000.0
_EXTENT = bounds(ge=-MAX_EXTENT_M, le=MAX_EXTENT_M)


@dataclass(frozen=True)
class AreaConfig:
    """The operating area, metres in the fleet's north-east frame."""

    north_min_m: float = field(default=-250.0, metadata=_EXTENT)
    north_max_m: float = field(default=250.0, metadata=_EXTENT)
    east_min_m: float = field(default=-250.0, metadata=_EXTENT)
    east_max_m: float = field(default=250.0, metadata=_EXTENT)

    def __post_init__(self) -> None:
        if not (self.north_min_m < self.north_max_m and self.east_min_m < self.east_max_m):
            raise ValueError(f"area must have min < max on both axes, got north "
                             f"[{self.north_min_m}, {self.north_max_m}] east "
                             f"[{self.east_min_m}, {self.east_max_m}]")

    @property
    def lo(self) -> np.ndarray:
        return np.array([self.north_min_m, self.east_min_m])

    @property
    def hi(self) -> np.ndarray:
        return np.array([self.north_max_m, self.east_max_m])

    def contains(self, pos_ne_m: np.ndarray) -> np.ndarray:
        p = np.asarray(pos_ne_m)
        return np.all((p >= self.lo) & (p <= self.hi), axis=-1)

    @property
    def centre(self) -> np.ndarray:
        return (self.lo + self.hi) / 2.0
