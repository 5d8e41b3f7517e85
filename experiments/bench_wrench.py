"""The planner's contact force against the external force the Franka would estimate for the same contact.

    python -m experiments.bench_wrench [--family tabletop shelf] [--instances 0-9] [--cache-dir DIR]
                                       [--budget 300] [--smoke] [--json PATH] [--markdown PATH]

The planner's number is a rollout's peak robot-object contact force (``Transition.peak_force``: per
object, the norm of MuJoCo's net contact force between the robot's subtree and that object, the
largest over objects and steps). The robot's number is its estimated external force at the hand:
the Franka estimates external joint torques ``tau_ext`` and from them the wrench at its
end-effector frame K, ``O_F_ext_hat_K = pinv(J_K^T) tau_ext`` (franky's ``Measure.FORCE_X/Y/Z``,
libfranka's Cartesian collision thresholds). For contacts with forces ``f_c`` (and contact
torques ``m_c``, condim 6) at points ``p_c`` on robot bodies ``b_c``, the ideal estimator's torques
are ``tau_ext = sum_c J_p(p_c, b_c)^T f_c + J_r(b_c)^T m_c``, with MuJoCo's Jacobians (``mj_jac``)
over the arm's 7 joints.

K is the MuJoCo Panda's ``tcp`` site (``panda_hand_tcp``, the Franka Hand's TCP, 0.1034 m beyond the
flange). The force part of ``pinv(J_K^T) tau`` does not depend on where K lies on the hand: moving
K's origin by r maps J_K to A J_K with A = [[I, -[r]x], [0, I]], and the unique least-squares
wrench changes by A^{-T}, which keeps the force and changes only the moment (the test checks it
against the flange, ``panda_link8``). So any K rigidly on the hand gives the same |F_est|.

Per CaSCo-Dijkstra plan (:func:`plan_path`, the benchmark's planner settings), every edge is
replayed in a fresh transition model as :func:`experiments.replay.replay_path` does (shortcut off,
one thread, each edge from the arrangement the previous one produced). The rollout's own code
path steps the physics: a :class:`WrenchProbe` stands in for the ``mujoco`` module in the model's
rollout setup and, after every ``mj_step`` with a robot-object contact, reads the contacts the
step's constraint solve used (``mj_contactForce``, rotated to the world frame). The model is told
to step one by one instead of in chunks (``RolloutSetup.chunked``), which MuJoCo's rollout
reproduces bit for bit; the bench checks that every edge's peak equals the plain replay's.

Per pushing edge (one with any robot-object contact): the peak of the planner's force, the peak of
the estimate, the estimate at the step of the planner's peak, their ratios, the robot link carrying
the largest contact force at the planner's peak, and the joint-torque equivalent force
``max_i |tau_i| / LEVER_ARMS[i]`` (the force at which the joint-torque thresholds of
``execution.reflexes`` fire). The estimate assumes a perfect model (no friction or inertia error);
a real Franka's estimate carries several newtons of model error on top.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from casco_robot.scene import Scene
from execution.reflexes import LEVER_ARMS
from planning.rollout import MujocoTransitionModel, RolloutOptions

LEVERS = np.array(LEVER_ARMS)
LEVERS[LEVERS <= 0] = np.inf


def hand_wrench(jac_k: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """The external wrench (force 3, moment 3) at K that the Franka estimates from ``tau`` (7):
    ``pinv(J_K^T) tau`` with ``jac_k`` the (6, 7) Jacobian of K (linear rows first)."""
    return np.asarray(np.linalg.pinv(jac_k.T) @ tau)


@dataclass
class ContactWrench:
    """One physics step's robot-object contacts: the planner's force (largest per-object net force, N),
    the ideal external joint torques (7, N m), the estimated hand wrench (6), and the robot link
    carrying the largest single contact force."""

    planner_force: float
    tau: np.ndarray
    wrench: np.ndarray
    link: str
    object_forces: np.ndarray  # (n_obj, 3) net force on the robot from each object, world frame

    @property
    def estimate(self) -> float:
        """|F_est|: the norm of the estimated force at the hand (N), franky's reaction quantity."""
        return float(np.linalg.norm(self.wrench[:3]))

    @property
    def net_force(self) -> float:
        """|sum of the forces of every object| (N): what a sensor at the hand would see for a rigid hand."""
        return float(np.linalg.norm(self.object_forces.sum(axis=0)))

    @property
    def joint_equivalent(self) -> float:
        """The contact force (N) at which the joint-torque thresholds (force x lever) would fire."""
        return float((np.abs(self.tau) / LEVERS).max())


def jacobian_k(mujoco: ModuleType, m: Any, d: Any, site: int) -> np.ndarray:
    """(6, 7) Jacobian of site ``site`` (linear rows, then angular) over the arm's joints, world frame."""
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, site)
    return np.vstack([jp[:, :7], jr[:, :7]])


def contact_wrench(
    mujoco: ModuleType, m: Any, d: Any, geom_is_robot: np.ndarray, geom_object: np.ndarray, k_site: int
) -> ContactWrench | None:
    """The robot-object contacts of ``d`` as they stand after a step (contacts, forces and kinematics
    of the step's forward pass); None without one."""
    n_obj = int(geom_object.max(initial=-1)) + 1
    obj_f = np.zeros((max(n_obj, 1), 3))
    tau = np.zeros(7)
    f6 = np.zeros(6)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    best, link = -1.0, ""
    for i in range(d.ncon):
        c = d.contact[i]
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        if c.efc_address < 0:
            continue
        if geom_is_robot[g1] and geom_object[g2] >= 0:
            rg, o, sign = g1, int(geom_object[g2]), -1.0  # the force on geom2 is +frame^T f: the robot's is minus
        elif geom_is_robot[g2] and geom_object[g1] >= 0:
            rg, o, sign = g2, int(geom_object[g1]), 1.0
        else:
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        frame = np.asarray(c.frame).reshape(3, 3)
        f = sign * (frame.T @ f6[:3])
        torque = sign * (frame.T @ f6[3:])
        body = int(m.geom_bodyid[rg])
        mujoco.mj_jac(m, d, jp, jr, np.asarray(c.pos), body)
        tau += jp[:, :7].T @ f + jr[:, :7].T @ torque
        obj_f[o] += f
        if float(np.linalg.norm(f)) > best:
            best, link = float(np.linalg.norm(f)), str(m.body(body).name)
    if best < 0:
        return None
    jk = jacobian_k(mujoco, m, d, k_site)
    planner = float(np.linalg.norm(obj_f, axis=1).max())
    return ContactWrench(planner, tau, hand_wrench(jk, tau), link, obj_f[:n_obj])


@dataclass
class EdgeWrench:
    """One replayed edge's contact forces (N) and the hand estimate (see the module docstring)."""

    edge: tuple[int, int]
    peak_force: float = 0.0  # the rollout's Transition.peak_force (the planner's number)
    peak_true: float = 0.0  # the same, recomputed from the contacts
    peak_net: float = 0.0  # largest |net force over all objects| over the edge
    peak_estimate: float = 0.0  # largest |F_est| over the edge
    estimate_at_peak: float = 0.0  # |F_est| at the step of the planner's peak
    link: str = ""  # robot link with the largest contact force at the planner's peak
    link_at_estimate_peak: str = ""
    peak_joint_equivalent: float = 0.0  # largest max_i |tau_i| / lever_i over the edge
    contact_steps: int = 0
    failure: str | None = None
    links: dict[str, int] = field(default_factory=dict)  # contact steps per link carrying the largest force

    @property
    def ratio_at_peak(self) -> float:
        """|F_est| / planner force at the planner's peak step."""
        return self.estimate_at_peak / self.peak_true if self.peak_true > 0 else float("nan")

    @property
    def ratio_of_peaks(self) -> float:
        """Peak |F_est| / peak planner force: the robot threshold per planner limit for this edge."""
        return self.peak_estimate / self.peak_true if self.peak_true > 0 else float("nan")

    def add(self, w: ContactWrench) -> None:
        """Fold one contact step in."""
        self.contact_steps += 1
        self.links[w.link] = self.links.get(w.link, 0) + 1
        est = w.estimate
        if w.planner_force > self.peak_true:
            self.peak_true, self.estimate_at_peak, self.link = w.planner_force, est, w.link
        if est > self.peak_estimate:
            self.peak_estimate, self.link_at_estimate_peak = est, w.link
        self.peak_net = max(self.peak_net, w.net_force)
        self.peak_joint_equivalent = max(self.peak_joint_equivalent, w.joint_equivalent)

    def record(self) -> dict[str, Any]:
        """A JSON-ready dict with the ratios."""
        out = asdict(self)
        out["edge"] = list(self.edge)
        out["ratio_at_peak"] = self.ratio_at_peak
        out["ratio_of_peaks"] = self.ratio_of_peaks
        return out


class WrenchProbe:
    """Stands in for the ``mujoco`` module in a transition model's rollout setup: every attribute is
    the module's, and ``mj_step`` steps, then folds the step's robot-object contacts into ``edge``."""

    def __init__(self, model: MujocoTransitionModel) -> None:
        self._mujoco: ModuleType = model.setup.mujoco
        w = model.world
        self._robot = np.asarray(w.geom_is_robot, dtype=bool)
        self._object = np.asarray(w.geom_object, dtype=int)
        self._site = int(w.tcp_site)
        self._n_obj = w.num_objects
        self.edge: EdgeWrench | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._mujoco, name)

    def mj_step(self, m: Any, d: Any) -> None:
        self._mujoco.mj_step(m, d)
        if self.edge is None or not self._n_obj:
            return
        if not (d.sensordata[: 5 * self._n_obj : 5] > 0.5).any():  # the model's contact sensors: no robot contact
            return
        w = contact_wrench(self._mujoco, m, d, self._robot, self._object, self._site)
        if w is not None:
            self.edge.add(w)


def replay_wrench(
    scene: Scene, vertex_configs: np.ndarray, path: list[int], options: RolloutOptions | None = None
) -> list[EdgeWrench]:
    """Replay ``path`` as :func:`experiments.replay.replay_path` does, one :class:`EdgeWrench` per
    edge up to and including a failed one."""
    opts = replace(options or RolloutOptions(), shortcut=False, workers=1)
    model = MujocoTransitionModel(scene, vertex_configs, opts, start_arrangement=scene.arrangement())
    probe = WrenchProbe(model)
    model.setup.mujoco = probe  # type: ignore[assignment]  # the probe is the module plus a recording mj_step
    model.setup.chunked = False  # one mj_step at a time: the probe sees every step (same physics)
    out: list[EdgeWrench] = []
    try:
        x = scene.arrangement()
        for u, v in zip(path[:-1], path[1:]):
            probe.edge = ew = EdgeWrench((int(u), int(v)))
            t = model.simulate(x, (int(u), int(v)))
            ew.peak_force, ew.failure = float(t.peak_force), t.failure
            out.append(ew)
            if not t.ok or t.arrangement is None:
                break
            x = t.arrangement
    finally:
        probe.edge = None
        model.close()
    return out


def plan_path(
    family: str, instance: int, cache_dir: str | None, budget_s: float, n_nodes: int = 1200, n_routes: int = 30
) -> tuple[Scene, np.ndarray, list[int], RolloutOptions]:
    """The CaSCo-Dijkstra path of a benchmark instance with the benchmark's planner settings
    (experiments.runner.job_records): scene, roadmap configurations, path, rollout options."""
    from casco_robot.instances import benchmark_instance
    from planning.baselines import run_method
    from planning.planner import Planner, PlannerOptions, planner_search_options
    from planning.roadmap import RoadmapParams
    from risk.report import risks_vector

    scene = benchmark_instance(family, instance)
    risks = risks_vector(scene)
    params = RoadmapParams(n_nodes=n_nodes, n_routes=n_routes, seed=0, workers=1)
    planner = Planner(scene, risks, PlannerOptions(roadmap=params, cache_dir=cache_dir))
    try:
        res = run_method(planner, "casco_dijkstra", planner_search_options(time_budget_s=budget_s))
        return scene, planner.roadmap.configs.copy(), [int(v) for v in res.path], planner.options.rollout
    finally:
        planner.close()


def link_sample(n_configs: int, seed: int = 0) -> dict[str, dict[str, float]]:
    """|F_est| / |F| for a unit force in a random direction at the centre of each collision mesh of each
    link, at ``n_configs`` uniform configurations of the Panda's joint ranges (the bare arm, base at the
    origin): per link, the ratio's p10, median, p90, min and max (what a contact there reads as)."""
    import mujoco

    from casco_robot.robot import Q_MAX, Q_MIN, mujoco_robot_spec

    m = mujoco_robot_spec().compile()
    d = mujoco.MjData(m)
    site = m.site("tcp").id
    rng = np.random.default_rng(seed)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    ratios: dict[str, list[float]] = {}
    for _ in range(n_configs):
        d.qpos[:7] = rng.uniform(Q_MIN, Q_MAX)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jk = jacobian_k(mujoco, m, d, site)
        for g in range(m.ngeom):
            body = int(m.geom_bodyid[g])
            name = str(m.body(body).name)
            if body == 0 or name == "panda_link0":
                continue
            f = rng.normal(size=3)
            f /= np.linalg.norm(f)
            mujoco.mj_jac(m, d, jp, jr, d.geom_xpos[g], body)
            ratios.setdefault(name, []).append(float(np.linalg.norm(hand_wrench(jk, jp[:, :7].T @ f)[:3])))
    return {
        k: {"p10": _pct(v, 10), "median": _pct(v, 50), "p90": _pct(v, 90), "min": min(v), "max": max(v)}
        for k, v in ratios.items()
    }


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def summarise(edges: list[dict[str, Any]]) -> dict[str, Any]:
    """Over pushing edges (planner peak > 0): the ratios' median and 10/90 percentiles, the share where
    the estimate exceeds the planner's force, and per link (at the planner's peak) the same."""
    push = [e for e in edges if e["peak_true"] > 0]
    at = [e["ratio_at_peak"] for e in push]
    of = [e["ratio_of_peaks"] for e in push]
    out: dict[str, Any] = {
        "edges": len(push),
        "ratio_at_peak": {"p10": _pct(at, 10), "median": _pct(at, 50), "p90": _pct(at, 90)},
        "ratio_of_peaks": {"p10": _pct(of, 10), "median": _pct(of, 50), "p90": _pct(of, 90)},
        "net_over_true": {
            k: _pct([e["peak_net"] / e["peak_true"] for e in push], q)
            for k, q in (("p10", 10), ("median", 50), ("p90", 90))
        },
        "estimate_over_net": {
            k: _pct([e["peak_estimate"] / e["peak_net"] for e in push], q)
            for k, q in (("p10", 10), ("median", 50), ("p90", 90))
        },
        # above / below by more than 1 % (a hand contact reads exactly, up to rounding)
        "share_estimate_above_at_peak": float(np.mean([r > 1.01 for r in at])) if at else float("nan"),
        "share_peak_estimate_above": float(np.mean([r > 1.01 for r in of])) if of else float("nan"),
        "share_estimate_below_at_peak": float(np.mean([r < 0.99 for r in at])) if at else float("nan"),
        "share_peak_estimate_below": float(np.mean([r < 0.99 for r in of])) if of else float("nan"),
        "joint_equivalent_over_true": {
            k: _pct([e["peak_joint_equivalent"] / e["peak_true"] for e in push], q)
            for k, q in (("p10", 10), ("median", 50), ("p90", 90))
        },
    }
    links: dict[str, list[dict[str, Any]]] = {}
    for e in push:
        links.setdefault(e["link"], []).append(e)
    out["by_link"] = {
        k: {
            "edges": len(v),
            "median_ratio_of_peaks": _pct([e["ratio_of_peaks"] for e in v], 50),
            "min_ratio_of_peaks": min(e["ratio_of_peaks"] for e in v),
            "max_ratio_of_peaks": max(e["ratio_of_peaks"] for e in v),
            "median_peak_true": _pct([e["peak_true"] for e in v], 50),
        }
        for k, v in sorted(links.items())
    }
    return out


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def markdown(edges: list[dict[str, Any]], summary: dict[str, Any], worst: int = 8) -> str:
    """The summary tables: ratios over pushing edges, per link, the worst edges, every pushing edge."""
    s = summary
    lines = [
        f"Pushing edges: {s['edges']}.",
        "",
        "| quantity | p10 | median | p90 | share > 1.01 | share < 0.99 |",
        "|---|---|---|---|---|---|",
    ]
    for key, share, label in (
        ("ratio_at_peak", "estimate_above_at_peak", "F_est / F_planner at the planner's peak step"),
        ("ratio_of_peaks", "peak_estimate_above", "peak F_est / peak F_planner"),
        ("net_over_true", None, "peak F_net (all objects) / peak F_planner"),
        ("estimate_over_net", None, "peak F_est / peak F_net"),
        ("joint_equivalent_over_true", None, "peak max_i |tau_i|/lever_i / peak F_planner"),
    ):
        r = s[key]
        above = f"{s['share_' + share]:.2f}" if share else "-"
        below = f"{s['share_' + share.replace('above', 'below')]:.2f}" if share else "-"
        lines.append(_row([label, f"{r['p10']:.2f}", f"{r['median']:.2f}", f"{r['p90']:.2f}", above, below]))
    lines += [
        "",
        "| link at the planner's peak | edges | median peak F_planner (N) | ratio of peaks: median (min-max) |",
    ]
    lines.append("|---|---|---|---|")
    for link, v in s["by_link"].items():
        lines.append(
            _row(
                [
                    link,
                    str(v["edges"]),
                    f"{v['median_peak_true']:.0f}",
                    f"{v['median_ratio_of_peaks']:.2f} ({v['min_ratio_of_peaks']:.2f}-{v['max_ratio_of_peaks']:.2f})",
                ]
            )
        )
    push = sorted((e for e in edges if e["peak_true"] > 0), key=lambda e: e["ratio_of_peaks"])
    head = "| instance | edge | link | F_planner peak (N) | F_est peak (N) | F_est at planner's peak (N) | ratio of peaks | ratio at peak | joint-equivalent (N) |"
    lines += [
        "",
        f"Lowest {worst} and highest {worst} ratios of peaks:",
        "",
        head,
        "|---|---|---|---|---|---|---|---|---|",
    ]
    shown = push if len(push) <= 2 * worst else push[:worst] + push[-worst:]
    for e in shown:
        lines.append(
            _row(
                [
                    f"{e['family']} {e['instance']}",
                    f"{e['edge'][0]}-{e['edge'][1]}",
                    e["link"],
                    f"{e['peak_true']:.1f}",
                    f"{e['peak_estimate']:.1f}",
                    f"{e['estimate_at_peak']:.1f}",
                    f"{e['ratio_of_peaks']:.2f}",
                    f"{e['ratio_at_peak']:.2f}",
                    f"{e['peak_joint_equivalent']:.1f}",
                ]
            )
        )
    return "\n".join(lines) + "\n"


def link_table(sample: dict[str, dict[str, float]], n_configs: int) -> str:
    """The synthetic per-link table of :func:`link_sample`."""
    lines = [
        f"Unit force in a random direction at the centre of each collision mesh, {n_configs} uniform configurations:",
        "",
        "| link | p10 | median | p90 | min | max |",
        "|---|---|---|---|---|---|",
    ]
    for k, v in sample.items():
        lines.append(_row([k] + [f"{v[q]:.2f}" for q in ("p10", "median", "p90", "min", "max")]))
    return "\n".join(lines) + "\n"


def bench_instance(
    family: str, instance: int, cache_dir: str | None, budget_s: float, n_nodes: int, n_routes: int
) -> list[dict[str, Any]]:
    """Plan one instance, replay its path with the probe, check the probe changed no peak; edge records."""
    from experiments.replay import replay_path
    from risk.report import risks_vector

    scene, configs, path, rollout = plan_path(family, instance, cache_dir, budget_s, n_nodes, n_routes)
    if not path:
        return []
    edges = replay_wrench(scene, configs, path, rollout)
    plain = replay_path(scene, configs, path, risks_vector(scene), options=rollout)
    mine = [e.peak_force for e in edges]
    if mine != plain.edge_peak_forces:  # the probe must not change the physics
        raise RuntimeError(
            f"{family} {instance}: probed peaks {mine} differ from the replay's {plain.edge_peak_forces}"
        )
    out = []
    for e in edges:
        if e.peak_force > 0 and abs(e.peak_true - e.peak_force) > 1e-6 * max(1.0, e.peak_force):
            raise RuntimeError(f"{family} {instance} {e.edge}: contacts give {e.peak_true} N, sensors {e.peak_force} N")
        out.append({"family": family, "instance": instance, **e.record()})
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the bench (see the module docstring); prints progress and the tables, returns the summary."""
    from experiments.instances import parse_instances

    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument(
        "--family",
        nargs="+",
        default=["tabletop", "shelf"],
        help="families, each optionally with its own instances: tabletop shelf:0-4",
    )
    ap.add_argument("--instances", default="0-4", help="'N', 'N-M' or a comma list (default 0-4)")
    ap.add_argument("--cache-dir", default=".casco-cache", help="roadmap cache")
    ap.add_argument("--budget", type=float, default=300.0, help="search time budget (s)")
    ap.add_argument("--nodes", type=int, default=1200)
    ap.add_argument("--routes", type=int, default=30)
    ap.add_argument("--smoke", action="store_true", help="tabletop 0 on a 200-node, 4-route roadmap, 30 s budget")
    ap.add_argument("--link-samples", type=int, default=2000, help="configurations of the per-link synthetic table")
    ap.add_argument("--json", default=None, help="write the edge records and the summary here")
    ap.add_argument("--markdown", default=None, help="write the tables here")
    args = ap.parse_args(argv)
    if args.smoke:
        args.family, args.instances, args.nodes, args.routes, args.budget = ["tabletop"], "0", 200, 4, 30.0
        args.link_samples = 20
    edges: list[dict[str, Any]] = []
    for spec in args.family:
        fam, _, own = spec.partition(":")
        if fam not in ("tabletop", "shelf"):
            raise SystemExit(f"--family: {fam!r} is neither tabletop nor shelf")
        for i in parse_instances(own or args.instances):
            t0 = time.perf_counter()
            recs = bench_instance(fam, i, args.cache_dir, args.budget, args.nodes, args.routes)
            edges += recs
            pushes = [r for r in recs if r["peak_true"] > 0]
            desc = ", ".join(f"{r['link']} {r['peak_true']:.0f}->{r['peak_estimate']:.0f} N" for r in pushes)
            print(
                f"{fam} {i}: {len(recs)} edges, {len(pushes)} pushing ({desc}) {time.perf_counter() - t0:.1f} s",
                flush=True,
            )
    summary = summarise(edges)
    summary["link_sample"] = sample = link_sample(args.link_samples)
    text = markdown(edges, summary) + "\n" + link_table(sample, args.link_samples)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps({"edges": edges, "summary": summary}, indent=1))
    if args.markdown:
        Path(args.markdown).write_text(text)
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
