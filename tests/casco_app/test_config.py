import tomllib
from dataclasses import dataclass

import pytest

from casco_app.config import fill, load_toml, to_toml
from casco_robot.errors import ConfigError


@dataclass
class Opts:
    nodes: int = 1200
    speed: float = 0.5
    heuristic: str = "max"
    tol: tuple[float, float] = (0.01, 10.0)
    verbose: bool = False
    budget: float | None = None


def test_fill_applies_and_checks_values():
    o = fill(Opts, {"nodes": 200, "speed": 1, "tol": [0.02, 5]}, "roadmap")
    assert o == Opts(nodes=200, speed=1.0, tol=(0.02, 5.0))
    assert fill(Opts, {"budget": 3}, "search").budget == 3.0
    with pytest.raises(ConfigError, match=r"\[roadmap\]: unknown key\(s\) \['node'\]; valid keys are \['nodes'"):
        fill(Opts, {"node": 3}, "roadmap")
    with pytest.raises(ConfigError, match=r"\[roadmap\].nodes: expected an integer"):
        fill(Opts, {"nodes": "many"}, "roadmap")
    with pytest.raises(ConfigError, match="expected 2 values"):
        fill(Opts, {"tol": [1.0]}, "x")


def test_toml_round_trip(tmp_path):
    text = to_toml({"roadmap": Opts(nodes=50)})
    f = tmp_path / "c.toml"
    f.write_text(text)
    doc = load_toml(f)
    assert fill(Opts, doc["roadmap"], "roadmap") == Opts(nodes=50)
    f.write_text("[roadmap\nnodes=")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_toml(f)
    assert tomllib.loads(text)
