"""Transition-model fidelity benchmark: verdict stability, rollouts ending at the cap, settling cost.

    python -m experiments.bench_transition [--instances 0-3] [--edges 200] [--perturb 5] [--smoke]
                                           [--physics new|old] [--cache-dir DIR] [--classify]
                                           [--ensemble N] [--vote union|mode] [--skip both|on|off|none]

1. Real searches: the planner's default search on benchmark instances of both families
   (:mod:`experiments.instances`); every physics rollout the search runs is recorded as a query
   (start arrangement, edge) with its verdict. Per search: planning time, rollouts, rollouts that
   ended at the settle cap ("unsettled"), simulated settle time.
2. Verdict stability: ``--edges`` queries drawn evenly from the recorded ones are re-simulated in
   ``--perturb`` perturbed copies of their scene: every object shifted horizontally by up to
   ``--shift`` (m) and turned about the vertical by up to ``--turn`` (deg), the same rigid nudge
   applied to the episode start X0 and to the query's arrangement, so a nudge of the scene and not a
   displacement. An edge is stable when (direct set, cascade set, failure) is the same in the
   unperturbed and every perturbed rollout. Reported with the free-prefix skip on and off.
3. Settle-phase options on the same queries: CPU ms per rollout and agreement with the default,
   for the settle step (``RolloutOptions.settle_timestep``), noslip iterations in the settle phase
   and MuJoCo island sleeping (``PhysicsOptions.sleep``). CPU time, not wall time: the figures
   hold on a shared machine.

``--classify`` says per flipping edge which object's membership changes and its largest
displacement over the tolerance in each rollout (near the tolerance, or a bifurcation of the
physics), or which failures alternate. ``--ensemble N`` / ``--vote`` measure the ensemble verdict
(``RolloutOptions.ensemble``) the same way: each nudged scene gets its own ensemble.

``--physics old`` runs everything with the transition model's previous settings (soft pyramidal
cones, one rolling resistance for all, 3 s settle cap, blocked at the first 2 cm sample) as a
baseline on the same code. ``--smoke`` is a seconds-long run of every stage.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from casco_robot.instances import benchmark_instance
from casco_robot.robot_settings import RobotSettings
from casco_robot.scene import Arrangement, Scene
from casco_robot.world import PhysicsOptions
from experiments.instances import parse_instances
from planning.planner import Planner, PlannerOptions
from planning.rollout import MujocoTransitionModel, RolloutOptions
from planning.rollout import nudge_arrangement as nudge
from planning.transition import Transition
from risk.levels import RiskWeights
from risk.report import risks_vector

if TYPE_CHECKING:
    from planning.rollout import EdgeData as _EdgeData

Recorded = tuple[Arrangement, tuple[int, int], Transition]  # a rollout a search ran: (X, edge, its outcome)
Episode = tuple[Scene, np.ndarray, list[Recorded]]  # a search's scene, roadmap configurations and rollouts
Verdict = tuple[int, int, str | None]  # (direct set, cascade set, failure) of a rollout


def old_settings() -> RolloutOptions:
    """The transition model's settings before issue 16 (the baseline of ``--physics old``)."""
    phys = PhysicsOptions(cone="pyramidal", impratio=1.0, rolling_friction=0.001, torsional_friction=0.005)
    return RolloutOptions(
        robot=RobotSettings(settle_cap=3.0),
        settle_timestep=None,
        blocked_duration=1e-6,
        blocked_peak=0.02,
        physics=phys,
    )


def record_rollouts(model: MujocoTransitionModel) -> list[Recorded]:
    """Wrap ``model._rollout`` so that every physics rollout appends (arrangement, edge, transition)."""
    log: list[Recorded] = []
    inner = model._rollout

    def recording(x: Arrangement, ed: _EdgeData) -> Transition:
        tr = inner(x, ed)
        log.append((x, ed.key, tr))
        return tr

    setattr(model, "_rollout", recording)  # noqa: B010  (a hook on this instance; mypy refuses assigning a method)
    return log


def run_searches(
    families: list[str],
    instances: list[int],
    rollout_opts: RolloutOptions,
    cache_dir: str | None,
    log: Callable[..., None] = print,
) -> tuple[list[dict], list[Episode]]:
    """Plan every instance with the planner's default search; returns per-search rows and the recorded queries."""
    weights = RiskWeights()
    rows: list[dict] = []
    episodes: list[Episode] = []
    for family in families:
        for i in instances:
            scene = benchmark_instance(family, i)
            risks = risks_vector(scene, weights)
            with Planner(scene, risks, PlannerOptions(rollout=rollout_opts, cache_dir=cache_dir)) as planner:
                assert isinstance(planner.model, MujocoTransitionModel)  # nominal options: no hypotheses
                rec = record_rollouts(planner.model)
                t, c = time.perf_counter(), time.process_time()
                res = planner.plan()
                wall, cpu = time.perf_counter() - t, time.process_time() - c
                st = planner.model.stats
                row = dict(
                    name=f"{family}-{i}",
                    family=family,
                    status=res.search.status,
                    cost=res.search.cost,
                    time_s=wall,
                    cpu_s=cpu,
                    rollouts=st.rollouts,
                    capped=st.failures.get("unsettled", 0),
                    failures=dict(st.failures),
                    settle_s=st.settle_time,
                    sim_s=st.simulation_time,
                    peak_force=st.max_peak_force,
                )
                rows.append(row)
                episodes.append((scene, planner.roadmap.configs, rec))
                log(
                    f"  {row['name']:<12} {row['status']:<8} cost {row['cost']:<6} {wall:7.2f} s wall {cpu:6.2f} s CPU  rollouts {row['rollouts']:3d}  "
                    f"at cap {row['capped']:2d}  settle {st.settle_time:6.1f} s simulated  failures {row['failures']}",
                    flush=True,
                )
    return rows, episodes


def pick_queries(episodes: list[Episode], n: int, seed: int = 0) -> list[tuple[int, int]]:
    """``n`` recorded queries spread evenly over the episodes (as many from each as it has, round robin)."""
    rng = np.random.default_rng(seed)
    pools = [list(rng.permutation(len(rec))) for _, _, rec in episodes]
    out: list[tuple[int, int]] = []
    while len(out) < n and any(pools):
        for k, pool in enumerate(pools):
            if pool and len(out) < n:
                out.append((k, int(pool.pop())))
    return out


def verdict(tr: Transition) -> Verdict:
    return (tr.direct, tr.cascade, tr.failure)


class _Diagnosed:
    """Per-rollout diagnostics for ``--classify``: each object's largest distance (m) and turn (rad)
    from its episode-start pose over the rollout, and the failure detail; ``last`` holds those of the
    model's last rollout (installed by :func:`diagnose`)."""

    def __init__(self) -> None:
        self.last: dict[str, Any] = {}


def diagnose(model: MujocoTransitionModel) -> _Diagnosed:
    """Make ``model``'s rollouts record :class:`_Diagnosed` figures; the record they update."""
    from planning.simulate import Rollout as base

    probe = _Diagnosed()

    class Rollout(base):
        __slots__ = ("dmax", "rmax")
        dmax: np.ndarray
        rmax: np.ndarray

        def _track_displacement(self, c: int) -> None:
            super()._track_displacement(c)
            n = self.setup.n_obj
            if not n:
                return
            obj = self.ctx.qbuf[:c, 7 : 7 + 7 * n].reshape(c, n, 7)
            p0, q0 = self.setup.x0.positions, self.setup.x0.quaternions
            d = np.sqrt(((obj[:, :, :3] - p0) ** 2).sum(-1)).max(0)
            r = (2 * np.arccos(np.clip(np.abs((obj[:, :, 3:] * q0).sum(-1)), 0, 1))).max(0)
            self.dmax = np.maximum(getattr(self, "dmax", d), d) if hasattr(self, "dmax") else d
            self.rmax = np.maximum(self.rmax, r) if hasattr(self, "rmax") else r

        def _verdict(self, x: Arrangement, ed: _EdgeData) -> Transition:
            tr = super()._verdict(x, ed)
            probe.last = dict(
                dmax=getattr(self, "dmax", np.zeros(self.setup.n_obj)),
                rmax=getattr(self, "rmax", np.zeros(self.setup.n_obj)),
                detail=tr.detail,
                touched=int(sum(1 << i for i in np.nonzero(self.touched)[0])),
            )
            return tr

    model._rollout_cls = Rollout
    return probe


def stability(
    episodes: list[Episode],
    picks: list[tuple[int, int]],
    opts: RolloutOptions,
    perturb: int,
    shift: float,
    turn_deg: float,
    seed: int = 1,
    diag: dict[tuple[int, int], list[dict[str, Any]]] | None = None,
) -> tuple[dict[tuple[int, int], list[Verdict]], int]:
    """Per picked query: the verdicts of the unperturbed rollout and of ``perturb`` nudged scenes
    (with ``diag`` a dict, each rollout's :func:`diagnose` figures are appended to ``diag[query]``)."""
    rng = np.random.default_rng(seed)
    by_ep: dict[int, list[int]] = {}
    for k, j in picks:
        by_ep.setdefault(k, []).append(j)
    results: dict[tuple[int, int], list[Verdict]] = {}
    steps = 0
    for k, js in by_ep.items():
        scene, V, rec = episodes[k]
        x0 = scene.arrangement()
        n = len(scene.objects)
        base = MujocoTransitionModel(scene, V, replace(opts, shortcut=False, workers=1), start_arrangement=x0)
        probe = diagnose(base) if diag is not None else None
        for j in js:
            x, e, _ = rec[j]
            results[(k, j)] = [verdict(base.simulate(x, e))]
            if diag is not None and probe is not None:
                diag.setdefault((k, j), []).append(probe.last)
        steps += base.stats.physics_steps
        base.close()
        for _ in range(perturb):
            r = shift * np.sqrt(rng.uniform(0, 1, n))  # uniform over the disk of radius shift
            ang = rng.uniform(0, 2 * np.pi, n)
            dxy = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
            dth = np.radians(rng.uniform(-turn_deg, turn_deg, n))
            x0p = nudge(x0, dxy, dth)
            model = MujocoTransitionModel(scene, V, replace(opts, shortcut=False, workers=1), start_arrangement=x0p)
            probe = diagnose(model) if diag is not None else None
            for j in js:
                x, e, _ = rec[j]
                results[(k, j)].append(verdict(model.simulate(nudge(x, dxy, dth), e)))
                if diag is not None and probe is not None:
                    diag[(k, j)].append(probe.last)
            steps += model.stats.physics_steps
            model.close()
    return results, steps


def classify(
    res: dict[tuple[int, int], list[Verdict]],
    diag: dict[tuple[int, int], list[dict[str, Any]]],
    episodes: list[Episode],
    tol: float,
    rot_tol: float,
    log: Callable[..., None] = print,
) -> dict[str, int]:
    """What makes each unstable edge flip: per flipping object, whether its membership is decided at
    the displacement tolerance (largest displacement within a factor 2 of it on both sides: "near
    tolerance") or by a bifurcation of the physics (displaced far beyond it in some runs, hardly moved
    in others: "bifurcation"), or whether it only switches between A and B (grazing contact); and for
    failure flips which failure. Returns counts per class; prints one line per flipping edge."""
    counts: dict[str, int] = {}
    for key, v in res.items():
        if len(set(v)) == 1:
            continue
        k, _j = key
        names = [o.name for o in episodes[k][0].objects]
        ds = diag[key]
        fails = sorted({str(x[2]) for x in v})
        classes = []
        if len(fails) > 1:
            classes.append("failure " + "/".join(fails))
        ok = [(x, d) for x, d in zip(v, ds) if x[2] is None]
        lines = []
        if len({(x[0], x[1]) for x, _ in ok}) > 1:
            n = len(names)
            for i in range(n):
                mem = [(x[0] >> i & 1) * 1 + (x[1] >> i & 1) * 2 for x, _ in ok]  # 0 none, 1 direct, 2 cascade
                if len(set(mem)) == 1:
                    continue
                dm = [d["dmax"][i] for _, d in ok]
                rm = [d["rmax"][i] for _, d in ok]
                # scale of the displacement relative to the tolerance: max of position / rot ratio
                scale = [max(a / tol, b / rot_tol) for a, b in zip(dm, rm)]
                if 0 not in mem:
                    c = "direct<->cascade"
                else:
                    inside = [s_ for s_, m_ in zip(scale, mem) if m_ == 0]
                    outside = [s_ for s_, m_ in zip(scale, mem) if m_ != 0]
                    c = "near tolerance" if max(outside) < 2.0 and min(inside) > 0.5 else "bifurcation"
                classes.append(c)
                lines.append(
                    f"{names[i]} {''.join('-DC'[m] for m in mem)} disp/tol {' '.join(f'{s_:.2f}' for s_ in scale)} ({c})"
                )
        for c in set(classes):
            counts[c] = counts.get(c, 0) + 1
        details = "; ".join(sorted({d["detail"].split(" at t=")[0] for d in ds if d["detail"]}))
        log(f"  {episodes[k][0].name}{key}: {'; '.join(lines) or '-'} | failures {fails} {details}", flush=True)
    return counts


def settle_options(
    episodes: list[Episode],
    picks: list[tuple[int, int]],
    opts: RolloutOptions,
    variants: list[tuple[str, RolloutOptions]],
) -> dict[str, dict[str, float]]:
    """Seconds per rollout and agreement with ``opts`` for each (name, options) variant, same queries."""
    out = {}
    ref = None
    for name, o in [("default", opts)] + variants:
        verdicts, wall, steps, settle = [], 0.0, 0, 0.0
        for k in sorted({k for k, _ in picks}):
            scene, V, rec = episodes[k]
            model = MujocoTransitionModel(
                scene, V, replace(o, shortcut=False, workers=1), start_arrangement=scene.arrangement()
            )
            for kk, j in picks:
                if kk == k:
                    x, e, _ = rec[j]
                    model._trajectory(model._edge(e))  # edge preparation outside the timing
                    t = time.process_time()
                    verdicts.append(verdict(model.simulate(x, e)))
                    wall += time.process_time() - t
            steps += model.stats.physics_steps
            settle += model.stats.settle_time
            model.close()
        if ref is None:
            ref = verdicts
        same = sum(a == b for a, b in zip(ref, verdicts))
        out[name] = dict(
            ms=1e3 * wall / max(len(verdicts), 1),
            steps=steps / max(len(verdicts), 1),
            same=same,
            n=len(verdicts),
            settle=settle / max(len(verdicts), 1),
        )
    return out


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="bench_transition", description=__doc__.splitlines()[0])
    ap.add_argument("--families", default="tabletop,shelf")
    ap.add_argument("--instances", default="0-3", help="benchmark instance indices per family: 'a-b' or a comma list")
    ap.add_argument("--edges", type=int, default=200, help="recorded queries to perturb")
    ap.add_argument("--perturb", type=int, default=5, help="nudged copies of the scene per query")
    ap.add_argument("--shift", type=float, default=0.001, help="largest horizontal shift per object (m)")
    ap.add_argument("--turn", type=float, default=1.0, help="largest turn about the vertical per object (deg)")
    ap.add_argument(
        "--physics", choices=("new", "old"), default="new", help="old: the settings before issue 16 (baseline)"
    )
    ap.add_argument("--no-options", action="store_true", help="skip the settle-phase option comparison")
    ap.add_argument(
        "--skip",
        choices=("both", "on", "off", "none"),
        default="both",
        help="free-prefix skip settings to measure stability with",
    )
    ap.add_argument("--cache-dir", default=".casco-cache", help="roadmap cache directory")
    ap.add_argument("--classify", action="store_true", help="say per flipping edge which object flips and how")
    ap.add_argument("--vote", choices=("union", "mode"), default="union", help="RolloutOptions.ensemble_vote")
    ap.add_argument(
        "--ensemble", type=int, default=1, help="RolloutOptions.ensemble: rollouts per verdict (nudged copies of X)"
    )
    ap.add_argument("--smoke", action="store_true", help="one instance per family, 6 queries, 2 perturbations")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.smoke:
        args.instances, args.edges, args.perturb = "0", 6, 2
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    opts = old_settings() if args.physics == "old" else RolloutOptions()
    opts = replace(opts, ensemble=args.ensemble, ensemble_vote=args.vote)
    print(
        f"physics: {args.physics}, ensemble {args.ensemble} ({args.vote}); machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}",
        flush=True,
    )

    rows, episodes = _searches(families, args, opts)
    picks = _stability(args, opts, rows, episodes)
    if not args.no_options:
        _settle_options(opts, episodes, picks)
    return 0


def _searches(families: list[str], args: argparse.Namespace, opts: RolloutOptions) -> tuple[list[dict], list[Episode]]:
    """The planner's searches on the benchmark instances, recording their rollout queries; one line per family."""
    print("\n== searches (planner default) ==", flush=True)
    rows, episodes = run_searches(families, parse_instances(args.instances), opts, args.cache_dir)
    for fam in families:
        rs = [r for r in rows if r["family"] == fam]
        if rs:
            print(
                f"{fam}: median planning time {statistics.median(r['time_s'] for r in rs):.2f} s wall, "
                f"{statistics.median(r['cpu_s'] for r in rs):.2f} s CPU, rollouts at the cap per search "
                f"{[r['capped'] for r in rs]}, median rollouts {statistics.median(r['rollouts'] for r in rs):.0f}, "
                f"peak contact force per search {[round(r['peak_force']) for r in rs]} N",
                flush=True,
            )
    return rows, episodes


def _stability(
    args: argparse.Namespace, opts: RolloutOptions, rows: list[dict], episodes: list[Episode]
) -> list[tuple[int, int]]:
    """Verdict stability of the picked recorded queries under nudges, per free-prefix skip setting; the picks."""
    recorded = sum(len(rec) for _, _, rec in episodes)
    picks = pick_queries(episodes, args.edges)
    fam_of = {k: episodes[k][0].name for k in range(len(episodes))}
    print(
        f"\n== verdict stability: {len(picks)} of {recorded} recorded rollouts, {args.perturb} nudges "
        f"(<= {args.shift * 1e3:.1f} mm, <= {args.turn:.1f} deg per object) ==",
        flush=True,
    )
    for skip in {"both": (True, False), "on": (True,), "off": (False,), "none": ()}[args.skip]:
        o = replace(opts, skip_free_prefix=skip)
        t = time.perf_counter()
        diag: dict[tuple[int, int], list[dict[str, Any]]] | None = {} if args.classify else None
        res, steps = stability(episodes, picks, o, args.perturb, args.shift, args.turn, diag=diag)
        stable = {key: len(set(v)) == 1 for key, v in res.items()}
        per_fam: dict[str, tuple[int, int]] = {}
        for (k, _j), ok in stable.items():
            fam = rows[k]["family"]
            a, b = per_fam.get(fam, (0, 0))
            per_fam[fam] = (a + ok, b + 1)
        n_ok = sum(stable.values())
        # what the search's cost sees: the displaced set Y = A | B (pay-once risk) and the failure
        n_y = sum(len({(a | b, f) for a, b, f in v}) == 1 for v in res.values())
        fails = sum(v[0][2] is not None for v in res.values())
        print(
            f"free-prefix skip {'on ' if skip else 'off'}: stable {n_ok}/{len(stable)} = {n_ok / max(len(stable), 1):.1%} "
            f"({', '.join(f'{f} {a}/{b}' for f, (a, b) in per_fam.items())}); stable on (displaced set, failure) {n_y}/{len(stable)} = "
            f"{n_y / max(len(stable), 1):.1%}; unperturbed failures {fails}; "
            f"{time.perf_counter() - t:.0f} s",
            flush=True,
        )
        flips: dict[str, int] = {}
        for _key, v in res.items():
            if len(set(v)) > 1:
                kinds = (
                    "failure"
                    if len({x[2] for x in v}) > 1
                    else "direct set"
                    if len({x[0] for x in v}) > 1
                    else "cascade set only"
                )
                flips[kinds] = flips.get(kinds, 0) + 1
        if flips:
            print(
                f"  what flips: {flips}; e.g. {[(fam_of[k], res[(k, j)]) for (k, j) in list(res)[:200] if len(set(res[(k, j)])) > 1][:3]}",
                flush=True,
            )
        if diag is not None:
            counts = classify(res, diag, episodes, o.position_tolerance, o.rotation_tolerance)
            print(f"  flipping edges by class (an edge may count in several): {counts}", flush=True)
    return picks


def _settle_options(opts: RolloutOptions, episodes: list[Episode], picks: list[tuple[int, int]]) -> None:
    """The settle-phase option variants against the default on the same queries."""
    print("\n== settle-phase options (same queries, one rollout each) ==", flush=True)
    variants = [
        ("settle step 2 ms", replace(opts, settle_timestep=None)),
        ("settle step 6 ms", replace(opts, settle_timestep=0.006)),
        ("settle noslip 2", replace(opts, settle_noslip_iterations=2)),
        ("island sleep", replace(opts, physics=replace(opts.physics, sleep=True))),
        (
            "rest 4 mm/s 0.1/s",
            replace(opts, robot=replace(opts.robot, settle_linear_speed=0.004, settle_angular_speed=0.1)),
        ),
        (
            "settle step 6 ms, rest 4 mm/s 0.1/s",
            replace(
                opts,
                settle_timestep=0.006,
                robot=replace(opts.robot, settle_linear_speed=0.004, settle_angular_speed=0.1),
            ),
        ),
    ]
    table = settle_options(episodes, picks, opts, variants)
    for name, r in table.items():
        print(
            f"{name:<18} {r['ms']:7.1f} CPU ms/rollout  {r['steps']:6.0f} steps  {r['settle']:5.2f} s settle simulated  "
            f"same verdict as default {r['same']}/{r['n']}",
            flush=True,
        )


if __name__ == "__main__":
    raise SystemExit(main())
