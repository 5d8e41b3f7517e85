"""A roadmap cache that cannot be written is a warning; planning goes on with the built roadmap (issue 31)."""

from __future__ import annotations

import errno
import os

import numpy as np
import pytest

from casco_robot.scenarios import tabletop
from planning import roadmap as rm
from planning.roadmap import RoadmapCacheWarning, RoadmapParams, build_roadmap, load_or_build

PARAMS = RoadmapParams(n_nodes=150, k_neighbors=10, n_routes=3, seed=3)


@pytest.fixture(scope="module")
def scene():
    return tabletop(0, 3)


@pytest.fixture(scope="module")
def built(scene):
    return build_roadmap(scene, PARAMS, progress=False)


def test_a_full_disk_while_caching_the_roadmap_warns_and_returns_it(scene, built, tmp_path, monkeypatch):
    monkeypatch.setattr(rm, "build_roadmap", lambda *a, **k: built)

    def full(f, **arrays):
        f.write(b"PK\x03\x04 partial")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(np, "savez", full)
    with pytest.warns(RoadmapCacheWarning, match="No space left on device") as w:
        got = load_or_build(scene, PARAMS, cache_dir=tmp_path, progress=False)
    assert got is built
    assert "without caching the roadmap" in str(w[0].message) and str(tmp_path) in str(w[0].message)
    assert list(tmp_path.iterdir()) == []  # no temporary, no cut-short cache file


def test_a_cache_folder_that_turned_into_a_file_warns(scene, built, tmp_path, monkeypatch):
    monkeypatch.setattr(rm, "build_roadmap", lambda *a, **k: built)
    blocked = tmp_path / "cache"
    blocked.write_text("not a folder")
    with pytest.warns(RoadmapCacheWarning, match="without caching"):
        assert load_or_build(scene, PARAMS, cache_dir=blocked, progress=False) is built
