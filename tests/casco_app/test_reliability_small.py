"""Smaller reliability items of issue 31: what the demo says it placed, recording manifests, empty
reports, commands that fail leaving folders behind."""

from __future__ import annotations

import json

import pytest

from casco_app import cli
from casco_app.cli import main
from casco_robot.errors import ConfigError
from casco_robot.jsondoc import check_writable_dir
from casco_robot.scenarios import shelf_instance, tabletop_instance


def _one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ----------------------------------------------------------------------------- demo --objects


def test_a_layout_that_cannot_hold_the_objects_asked_for_is_refused_naming_how_many_fit():
    with pytest.raises(ConfigError) as e:
        tabletop_instance(3, 60)
    msg = str(e.value)
    placed = int(msg.split("only ")[1].split(" ")[0])
    assert 0 < placed < 60 and "of the 60 objects" in msg and f"at most {placed}" in msg
    assert len(tabletop_instance(3, placed).objects) == placed  # and that many it does place
    with pytest.raises(ConfigError, match="shelf layout seed 0: only"):
        shelf_instance(0, 80)
    assert len(tabletop_instance(3).objects) >= 7  # the default count is the layout's own


def test_demo_with_more_objects_than_fit_is_one_line_before_it_claims_them(capsys):
    assert main(["demo", "--objects", "60", "--quiet"]) == 2
    cap = capsys.readouterr()
    assert "with 60 objects" not in cap.out
    line = _one_line(cap.err)
    assert line.startswith("casco-robot: error:") and "of the 60 objects" in line
