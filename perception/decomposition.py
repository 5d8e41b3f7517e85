"""Convex decomposition of non-convex completed bodies: CoACD in a subprocess, cached by mesh hash.

CoACD can take a minute or crash the interpreter on a bad mesh, so it runs in a child
process (``python -m perception.coacd_worker``) with a timeout. Results are cached on disk
as JSON keyed by a SHA-256 of the mesh (vertices rounded to 1e-7 m, faces) and the CoACD
parameters. On a timeout, a crash, or an empty result the convex hull is returned instead
and the reason is reported in ``DecompositionInfo.note``.

Cache entry ``<cache_dir>/<sha256>.json``: ``{"format": "casco-coacd-cache", "version": 1,
"key": "<sha256 mesh key>", "digest": "<sha256 of the parts>",
"parts": [{"vertices": [[x, y, z], ...], "faces": [[i, j, k], ...]}, ...]}``. An entry is served
only if its key is the one asked for and its parts match its digest (like the roadmap cache):
valid JSON with edited geometry would otherwise change every plan made on the object. A stale
or corrupted entry is recomputed with a ``DecompositionCacheWarning``; an unwritable cache
folder warns and decomposes without caching.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from casco_robot.errors import OutputError
from casco_robot.jsondoc import write_json_atomic

CACHE_FORMAT = "casco-coacd-cache"
CACHE_VERSION = 1
WORKER_MODULE = "perception.coacd_worker"


class DecompositionCacheWarning(UserWarning):
    """A decomposition cache entry was stale, corrupted or could not be written; the parts were recomputed."""


def default_cache_dir() -> Path:
    """``$CASCO_CACHE_DIR/coacd`` or ``~/.cache/casco-robot/coacd``."""
    root = os.environ.get("CASCO_CACHE_DIR")
    return Path(root) / "coacd" if root else Path.home() / ".cache" / "casco-robot" / "coacd"


@dataclass
class CoacdParams:
    """Parameters passed to ``coacd.run_coacd`` (part of the cache key)."""

    threshold: float = 0.08  # concavity threshold: lower = more, tighter parts (and slower)
    max_convex_hull: int = 6
    preprocess_resolution: int = 20
    resolution: int = 500
    mcts_nodes: int = 10
    mcts_iterations: int = 40
    seed: int = 0


@dataclass
class DecompositionOptions:
    """``enabled`` False returns the convex hull without running CoACD (fast, for tests and benchmarks)."""

    enabled: bool = True
    timeout: float = 60.0  # s per mesh
    cache_dir: Path | None = field(default_factory=default_cache_dir)  # None = no cache
    params: CoacdParams = field(default_factory=CoacdParams)


@dataclass
class DecompositionInfo:
    source: str  # "coacd" | "cache" | "hull"
    seconds: float
    note: str = ""


def mesh_key(vertices: np.ndarray, faces: np.ndarray, params: CoacdParams) -> str:
    h = hashlib.sha256()
    h.update(np.round(np.asarray(vertices, dtype=np.float64) * 1e7).astype(np.int64).tobytes())
    h.update(np.asarray(faces, dtype=np.int64).tobytes())
    h.update(json.dumps(asdict(params), sort_keys=True).encode())
    return h.hexdigest()


def convex_hull_part(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    hull = trimesh.Trimesh(np.asarray(vertices, dtype=float), process=False).convex_hull
    return np.asarray(hull.vertices), np.asarray(hull.faces)


def parts_digest(parts: Iterable[tuple[np.ndarray, np.ndarray]]) -> str:
    """SHA-256 over every part's vertices (float64) and faces (int64), with their shapes."""
    h = hashlib.sha256()
    for v, f in parts:
        v = np.ascontiguousarray(v, dtype=np.float64)
        f = np.ascontiguousarray(f, dtype=np.int64)
        h.update(str((v.shape, f.shape)).encode())
        h.update(v.tobytes())
        h.update(f.tobytes())
    return h.hexdigest()


def _read_cache(path: Path, key: str | None = None) -> tuple[list[tuple[np.ndarray, np.ndarray]] | None, str]:
    """The parts in ``path`` and "" when the entry is sound, else None and why it is not trusted."""
    try:
        doc = json.loads(path.read_text())
        if doc.get("format") != CACHE_FORMAT or doc.get("version") != CACHE_VERSION:
            return None, f"format/version is not {CACHE_FORMAT!r} {CACHE_VERSION}"
        if key is not None and doc.get("key") != key:
            return None, "it was written for another mesh or parameters (stale)"
        parts = [
            (
                np.asarray(p["vertices"], dtype=float).reshape(-1, 3),
                np.asarray(p["faces"], dtype=np.int64).reshape(-1, 3),
            )
            for p in doc["parts"]
        ]
        if not parts:
            return None, "it holds no parts"
        if doc.get("digest") != parts_digest(parts):
            return None, "its parts do not match its digest (edited or corrupted)"
        return parts, ""
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        return None, f"it cannot be read ({e})"  # a corrupted entry is recomputed, not trusted


def parts_doc(parts: list[tuple[np.ndarray, np.ndarray]], key: str | None = None) -> dict[str, Any]:
    """The cache document of ``parts`` (format in the module docstring); ``key``: the mesh key it is for."""
    doc = {"format": CACHE_FORMAT, "version": CACHE_VERSION, "key": key, "digest": parts_digest(parts)}
    doc["parts"] = [{"vertices": np.asarray(v).tolist(), "faces": np.asarray(f).tolist()} for v, f in parts]
    return doc


def run_coacd_subprocess(
    vertices: np.ndarray, faces: np.ndarray, params: CoacdParams, timeout: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """CoACD parts of a closed mesh, computed in a child process. Raises RuntimeError or TimeoutError."""
    with tempfile.TemporaryDirectory(prefix="casco-coacd-") as d:
        inp, out = Path(d) / "in.json", Path(d) / "out.json"
        inp.write_text(
            json.dumps(
                {
                    "vertices": np.asarray(vertices).tolist(),
                    "faces": np.asarray(faces).tolist(),
                    "params": asdict(params),
                }
            )
        )
        try:
            root = str(Path(__file__).resolve().parent.parent)  # so the child imports this same package
            env = dict(
                os.environ, PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
            )
            r = subprocess.run(
                [sys.executable, "-m", WORKER_MODULE, str(inp), str(out)],
                capture_output=True,
                text=True,
                timeout=timeout,
                env=env,
            )
        except subprocess.TimeoutExpired:
            raise TimeoutError(f"CoACD did not finish within {timeout} s") from None
        if r.returncode != 0 or not out.is_file():
            tail = (r.stderr or "").strip().splitlines()[-1:] or ["no output"]
            raise RuntimeError(f"CoACD worker failed (exit code {r.returncode}): {tail[0]}")
        parts, why = _read_cache(out)
        if not parts:
            raise RuntimeError(f"CoACD output unusable: {why}")
        return parts


def convex_parts(
    vertices: np.ndarray, faces: np.ndarray, options: DecompositionOptions | None = None
) -> tuple[list[tuple[np.ndarray, np.ndarray]], DecompositionInfo]:
    """Convex parts of a closed mesh: cached CoACD result, fresh CoACD result, or the convex hull."""
    opts = options or DecompositionOptions()
    t0 = time.perf_counter()
    if not opts.enabled:
        return [convex_hull_part(vertices)], DecompositionInfo("hull", time.perf_counter() - t0, "CoACD disabled")
    key = mesh_key(vertices, faces, opts.params)
    entry = opts.cache_dir / f"{key}.json" if opts.cache_dir is not None else None
    if entry is not None and entry.is_file():
        parts, why = _read_cache(entry, key)
        if parts:
            return parts, DecompositionInfo("cache", time.perf_counter() - t0)
        warnings.warn(
            f"recomputing convex decomposition: cache entry {entry} is not used: {why}",
            DecompositionCacheWarning,
            stacklevel=2,
        )
    try:
        parts = run_coacd_subprocess(vertices, faces, opts.params, opts.timeout)
    except (TimeoutError, RuntimeError, OSError) as e:
        return [convex_hull_part(vertices)], DecompositionInfo(
            "hull", time.perf_counter() - t0, f"fell back to the convex hull: {e}"
        )
    if entry is not None:
        try:
            write_json_atomic(entry, parts_doc(parts, key), indent=None)
        except OutputError as e:
            warnings.warn(f"decomposition not cached: {e}", DecompositionCacheWarning, stacklevel=2)
    return parts, DecompositionInfo("coacd", time.perf_counter() - t0)
