"""Packaging metadata (issue 31): the licence as an SPDX expression with its file, not the deprecated table."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_license_is_an_spdx_expression_with_its_file():
    doc = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    project = doc["project"]
    assert project["license"] == "MIT"  # not {text = "MIT"}, which setuptools deprecates
    assert project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License") and "casco-robot developers" in text
    # PEP 639 metadata (License-Expression, License-File) needs setuptools 77
    assert any(r.replace(" ", "").startswith("setuptools>=77") for r in doc["build-system"]["requires"])
