"""Parameters that survive a restart of `usv-swarm sitl`, as ardurover keeps each instance's
in its own `eeprom.bin` (and wipes them with `-w`).

Boat `index` keeps the parameters set over MAVLink (PARAM_SET) whose value differs from its
default in `<state_dir>/boat<index + 1>/params.parm`, an ArduPilot parameter file
(`NAME,VALUE` lines, `#` comments) that MAVProxy's `param load` and SITL's `--defaults` also
read. Setting a parameter back to its default drops it from the file. Values compare as
float32, the type ArduPilot stores. Every change rewrites the file atomically (a temporary
file renamed over it). At start the saved values are applied over the defaults; a file that
does not parse is reported by name and ignored (the boat starts with its defaults, and the
next change replaces the file), a name the boat does not have is reported and dropped.
Only `usv-swarm sitl` uses a store: in-process and lock-step missions stay stateless.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from bridge.recording import write_atomic

DEFAULT_STATE_DIR = Path("usv-swarm-state")
FILE_NAME = "params.parm"
_LINE = re.compile(r"\s*([A-Za-z0-9_]{1,16})\s*[,= \t]\s*(\S+)\s*")


class ParamsLike(Protocol):
    def default(self, name: str) -> float: ...


class ParamService(Protocol):
    """What a store needs of a boat's parameter service: apply saved values, report changes."""

    on_saved: Callable[[str, float], None] | None

    def restore(self, values: dict[str, float]) -> tuple[dict[str, float], list[str]]: ...


class Vehicle(Protocol):
    """What a store needs of a boat: its parameters' defaults and its parameter service."""

    params: ParamsLike
    param_protocol: ParamService


class CorruptParamFile(ValueError):
    pass


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _text(value: float) -> str:
    """Whole numbers without a fraction, others with every digit (repr round-trips)."""
    return str(int(value)) if value.is_integer() else repr(value)


def parse_param_file(text: str, path: Path) -> dict[str, float]:
    """`NAME,VALUE` lines (also `NAME VALUE`, `NAME=VALUE`) to values; blank and `#` lines
    skipped; CorruptParamFile naming the path and line for anything else or a non-finite
    value. A name given twice keeps its last value."""
    values: dict[str, float] = {}
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = _LINE.fullmatch(line)
        value = None
        if m is not None:
            try:
                value = float(m.group(2))
            except ValueError:
                value = None
        if value is None or not math.isfinite(value):
            raise CorruptParamFile(f"{path}: line {number}: expected NAME,VALUE with a finite "
                                   f"number, got {line.strip()[:60]!r}")
        values[m.group(1)] = value
    return values


class ParamStore:
    """The saved parameters of every boat of one `usv-swarm sitl` under `state_dir`; `warn`
    receives each problem found (a corrupt file, unknown names)."""

    def __init__(self, state_dir: Path, warn: Callable[[str], None]) -> None:
        self.state_dir = Path(state_dir)
        self.warn = warn
        self._saved: dict[int, dict[str, float]] = {}

    def path(self, index: int) -> Path:
        return self.state_dir / f"boat{index + 1}" / FILE_NAME

    def wipe(self, count: int) -> int:
        """Delete the files of boats 0..count-1 (`--wipe`); how many there were."""
        removed = 0
        for i in range(count):
            path = self.path(i)
            if path.exists():
                path.unlink()
                removed += 1
        return removed

    def load(self, index: int) -> dict[str, float]:
        """Boat `index`'s saved values, empty if it has no file or the file is corrupt."""
        path = self.path(index)
        try:
            text = path.read_bytes().decode("utf-8")
        except FileNotFoundError:
            return {}
        except (OSError, UnicodeDecodeError) as exc:
            self.warn(f"{path}: cannot read saved parameters ({exc}); ignored, boat {index + 1} "
                      f"starts with its defaults")
            return {}
        try:
            return parse_param_file(text, path)
        except CorruptParamFile as exc:
            self.warn(f"{exc}; file ignored, boat {index + 1} starts with its defaults "
                      f"(the next parameter change replaces it)")
            return {}

    def attach(self, index: int, boat: Vehicle) -> None:
        """Apply boat `index`'s saved values and save its later changes."""
        held, unknown = boat.param_protocol.restore(self.load(index))
        if unknown:
            self.warn(f"{self.path(index)}: no such parameter {', '.join(unknown)}; dropped")
        self._saved[index] = {k: v for k, v in held.items()
                              if _f32(v) != _f32(boat.params.default(k))}
        boat.param_protocol.on_saved = lambda name, value: self.save(index, name, value,
                                                            boat.params.default(name))

    def save(self, index: int, name: str, value: float, default: float) -> None:
        """Record `name` = `value` for boat `index` (dropped if it equals `default`) and
        rewrite its file."""
        saved = self._saved.setdefault(index, {})
        if _f32(value) == _f32(default):
            saved.pop(name, None)
        else:
            saved[name] = value
        lines = [f"# usv-swarm sitl boat {index + 1}: parameters changed from their defaults",
                 *(f"{k},{_text(v)}" for k, v in sorted(saved.items()))]
        try:
            write_atomic(self.path(index), "\n".join(lines) + "\n")
        except OSError as exc:  # the boat flies on; the change is not kept
            self.warn(f"{self.path(index)}: cannot save parameters ({exc})")
