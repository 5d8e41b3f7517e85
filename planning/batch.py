"""Worker processes for batched rollouts.

Each worker is forked from the process that owns the transition model, so it starts with an
identical compiled MuJoCo model (nothing is serialised: no pickle) and keeps it for its
lifetime. Queries and answers travel over pipes as raw bytes: a little-endian header of int64s
and the arrangement's float64 arrays. A worker runs the very same ``_rollout`` as the parent
with a full data reset per rollout, so batched results equal one-at-a-time results bit for bit.

Forking (rather than spawning) costs milliseconds and shares the model pages copy-on-write;
the pool is persistent, so the cost is paid once per transition model.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import struct
from multiprocessing.connection import wait

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.scene import Arrangement
from planning.transition import Transition


def _encode_arrangement(x: Arrangement) -> bytes:
    return (
        struct.pack("<q", len(x.key))
        + x.key
        + x.positions.astype("<f8").tobytes()
        + x.quaternions.astype("<f8").tobytes()
    )


def _decode_arrangement(buf: bytes, offset: int, n_obj: int) -> Arrangement:
    """The Arrangement exactly as encoded (arrays and key bit for bit; the constructor would renormalise)."""
    (k,) = struct.unpack_from("<q", buf, offset)
    key = bytes(buf[offset + 8 : offset + 8 + k])
    a = np.frombuffer(buf, dtype="<f8", offset=offset + 8 + k, count=7 * n_obj)
    p = np.array(a[: 3 * n_obj].reshape(n_obj, 3), dtype=float)
    q = np.array(a[3 * n_obj :].reshape(n_obj, 4), dtype=float)
    p.setflags(write=False)
    q.setflags(write=False)
    x = Arrangement.__new__(Arrangement)
    x.positions, x.quaternions, x.key, x._hash = p, q, key, hash(key)
    return x


def _encode_query(x: Arrangement, edge: tuple[int, int]) -> bytes:
    return struct.pack("<qq", edge[0], edge[1]) + _encode_arrangement(x)


def _decode_query(buf: bytes, n_obj: int) -> tuple[Arrangement, tuple[int, int]]:
    u, v = struct.unpack_from("<qq", buf, 0)
    return _decode_arrangement(buf, 16, n_obj), (u, v)


def _encode_result(tr: Transition, stats) -> bytes:
    head = {
        "failure": tr.failure,
        "detail": tr.detail,
        "direct": str(tr.direct),
        "cascade": str(tr.cascade),
        "simulated": tr.simulated,
        "peak_force": tr.peak_force,
        "stats": {
            "settle_steps": stats.settle_steps,
            "settle_time": stats.settle_time,
            "max_peak_force": stats.max_peak_force,
            "rollouts": stats.rollouts,
            "physics_steps": stats.physics_steps,
            "skipped_steps": stats.skipped_steps,
            "simulation_time": stats.simulation_time,
            "simulation_cpu_time": stats.simulation_cpu_time,
            "failures": stats.failures,
            "max_free_deviation": stats.max_free_deviation,
            "max_penetration": stats.max_penetration,
        },
    }
    h = json.dumps(head).encode()
    body = b""
    if tr.arrangement is not None:
        body = _encode_arrangement(tr.arrangement)
    return struct.pack("<q", len(h)) + h + body


def _decode_result(buf: bytes, n_obj: int, stats_type):
    (n,) = struct.unpack_from("<q", buf, 0)
    head = json.loads(buf[8 : 8 + n].decode())
    x = None
    if len(buf) > 8 + n:
        x = _decode_arrangement(buf, 8 + n, n_obj)
    s = head["stats"]
    st = stats_type(
        rollouts=s["rollouts"],
        physics_steps=s["physics_steps"],
        skipped_steps=s["skipped_steps"],
        simulation_time=s["simulation_time"],
        simulation_cpu_time=s["simulation_cpu_time"],
        failures=dict(s["failures"]),
        max_free_deviation=s["max_free_deviation"],
        max_penetration=s["max_penetration"],
        settle_steps=s["settle_steps"],
        settle_time=s["settle_time"],
        max_peak_force=s["max_peak_force"],
    )
    tr = Transition(
        x,
        int(head["direct"]),
        int(head["cascade"]),
        head["failure"],
        head["simulated"],
        head["detail"],
        float(head["peak_force"]),
    )
    return tr, st


def _worker_main(model, conn) -> None:
    n_obj = model.num_objects
    while True:
        try:
            buf = conn.recv_bytes()
        except EOFError:
            break
        if not buf:
            break
        x, edge = _decode_query(buf, n_obj)
        model.stats = type(model.stats)()
        try:
            tr = model._single(x, model._edge(edge))  # one rollout: the parent combines ensemble members
        except Exception as e:  # report instead of hanging the parent
            tr = Transition(None, 0, 0, "error", True, f"{type(e).__name__}: {e}")
        conn.send_bytes(_encode_result(tr, model.stats))
    conn.close()


class WorkerPool:
    """A persistent pool of forked rollout workers for one transition model."""

    def __init__(self, model, workers: int):
        if "fork" not in mp.get_all_start_methods():
            raise CascoError("batched rollouts need the 'fork' start method (POSIX); set RolloutOptions.workers=1")
        ctx = mp.get_context("fork")
        self.n_obj = model.num_objects
        self.stats_type = type(model.stats)  # the model's RolloutStats: the pool needs no import of it
        self.conns = []
        self.procs = []
        for _ in range(workers):
            parent, child = ctx.Pipe(duplex=True)
            p = ctx.Process(target=_worker_main, args=(model, child), daemon=True)
            p.start()
            child.close()
            self.conns.append(parent)
            self.procs.append(p)
        self.pid = os.getpid()

    def run(self, queries: list[tuple[Arrangement, tuple[int, int]]]):
        """(Transition, RolloutStats) per query, in query order; queries go to whichever worker is free."""
        results = [None] * len(queries)
        busy: dict = {}
        nxt = 0
        for conn in self.conns:
            if nxt >= len(queries):
                break
            conn.send_bytes(_encode_query(*queries[nxt]))
            busy[conn] = nxt
            nxt += 1
        while busy:
            for conn in wait(list(busy)):
                try:
                    buf = conn.recv_bytes()
                except EOFError:
                    raise CascoError("a rollout worker died") from None
                i = busy.pop(conn)
                tr, st = _decode_result(buf, self.n_obj, self.stats_type)
                if tr.failure == "error":
                    raise CascoError(f"rollout worker failed on query {i}: {tr.detail}")
                results[i] = (tr, st)
                if nxt < len(queries):
                    conn.send_bytes(_encode_query(*queries[nxt]))
                    busy[conn] = nxt
                    nxt += 1
        return results

    def close(self) -> None:
        """Stop the workers (only in the process that started them)."""
        if os.getpid() != self.pid:
            return
        for conn in self.conns:
            try:
                conn.send_bytes(b"")
                conn.close()
            except (OSError, ValueError):
                pass
        for p in self.procs:
            p.join(timeout=2.0)
            if p.is_alive():
                p.terminate()
        self.conns, self.procs = [], []
