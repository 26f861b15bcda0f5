from dataclasses import dataclass, field
from typing import Literal

import pytest

from bridge.config import ConfigError, bounds, from_dict, load_yaml, to_dict


@dataclass(frozen=True)
class Boat:
    max_speed_mps: float = field(default=2.0, metadata=bounds(gt=0))
    name: str = "b"


@dataclass(frozen=True)
class Harbour:
    boats: tuple[Boat, ...] = ()
    mode: Literal["central", "per_boat"] = "central"
    seed: int = 1
    tags: dict[str, float] = field(default_factory=dict)


def test_loads_nested_and_round_trips(tmp_path):
    p = tmp_path / "h.yaml"
    p.write_text("boats:\n  - {max_speed_mps: 3}\n  - {name: x}\nmode: per_boat\n")
    cfg = load_yaml(p, Harbour)
    assert cfg.boats == (Boat(3.0), Boat(name="x"))
    assert from_dict(Harbour, to_dict(cfg)) == cfg


def test_error_names_file_path_value_and_expectation(tmp_path):
    p = tmp_path / "harbour.yaml"
    p.write_text("boats:\n  - {}\n  - {}\n  - {max_speed_mps: -1.5}\n")
    with pytest.raises(ConfigError) as exc:
        load_yaml(p, Harbour)
    assert str(exc.value) == f"{p}: boats[2].max_speed_mps: must be > 0, got -1.5"


@pytest.mark.parametrize("data,message", [
    ({"mdoe": "central"}, "mdoe: unknown field (did you mean 'mode'?)"),
    ({"mode": "swarm"}, "mode: must be one of ['central', 'per_boat'], got 'swarm'"),
    ({"seed": 1.5}, "seed: must be an integer, got 1.5"),
    ({"seed": True}, "seed: must be an integer, got True"),
    ({"boats": 3}, "boats: must be a list, got 3"),
    ({"boats": [{"max_speed_mps": ".nan"}]}, "boats[0].max_speed_mps: must be a number"),
    ({"tags": {"a": "x"}}, "tags.a: must be a number, got 'x'"),
])
def test_bad_values(data, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(").replace(")", r"\)").replace("?", r"\?").replace(".", r"\.")):
        from_dict(Harbour, data, source="s.yaml")


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read file"):
        load_yaml(tmp_path / "missing.yaml", Harbour)
    bad = tmp_path / "bad.yaml"
    bad.write_text("boats: [\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_yaml(bad, Harbour)
