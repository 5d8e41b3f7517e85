"""Household objects as meshes, and a seeded benchmark family of them packed on a table.

The generated families (``casco_robot.scenarios``) are boxes and upright cylinders, which is what
perception completes a footprint into. Real household things are not: a bottle tapers and has a
neck, a milk carton a gable top, a mug a handle, a loaf of bread is domed and irregular, a lemon an
ellipsoid with tips, and cans and bottles lie on their side. This module models such objects from
revolution profiles and convex pieces, so a simulated camera renders them and perception can be
measured on shapes it does not assume (``python -m experiments.bench_perception --only packed
--family mesh``). The family is kept apart from ``scenarios.FAMILIES``: the planning benchmarks
and their verified instances draw from those.

Every object is a union of convex parts that do not overlap (each a valid MuJoCo geom, their
volumes add up), in a body frame at the center of its bounding box (in its own axes, z the table
normal): ``pose.position`` is the true center a reconstruction is measured against, as the center
of a generated box or cylinder is. (A tapered or necked body's center of mass lies lower: a wine
bottle's 3 cm below its bounding box's center; a completion from footprint and top estimates the
box's center, and its shape, not its center, carries the mass distribution.) Sizes and masses are those of common items (a 0.75 l wine bottle, a 1 l gable-top
milk carton, a 400 g food can, a 375 g cereal box, a 500 g loaf, a lemon).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np

from casco_robot.geometry import yaw_quat
from casco_robot.robot import Q_HOME
from casco_robot.scenarios import TABLE_TOP_Z, table_statics
from casco_robot.scene import Goal, MovableObject, Pose, Scene, Shape, Workspace

Profile = Sequence[tuple[float, float]]  # (radius, z) from the bottom up, m


def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    h = trimesh.Trimesh(points, process=False).convex_hull
    return np.asarray(h.vertices, dtype=float), np.asarray(h.faces, dtype=np.int64)


def _ring(r: float, z: float, sections: int) -> np.ndarray:
    a = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    return np.c_[r * np.cos(a), r * np.sin(a), np.full(sections, z)]


def revolution(profile: Profile, sections: int = 40) -> list[Shape]:
    """A body of revolution about z: one convex frustum per pair of consecutive profile rings (a
    neck narrower than the shoulder below it is still a stack of convex pieces)."""
    out = []
    for (r0, z0), (r1, z1) in zip(profile[:-1], profile[1:]):
        if z1 <= z0:
            raise ValueError(f"profile heights must increase, got {z0} then {z1}")
        v, f = _hull(np.concatenate([_ring(max(r0, 1e-4), z0, sections), _ring(max(r1, 1e-4), z1, sections)]))
        out.append(Shape.mesh(v, f))
    return out


def _box(lo: Sequence[float], hi: Sequence[float]) -> Shape:
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    return Shape.box((hi_a - lo_a) / 2, Pose.of((lo_a + hi_a) / 2))


def _transform(shapes: list[Shape], R: np.ndarray, t: Sequence[float] | np.ndarray) -> list[Shape]:
    """The parts moved by x -> R x + t (as meshes: a box or cylinder keeps its own kind only upright)."""
    from casco_robot.geometry import matrix_to_quat

    out = []
    for s in shapes:
        if s.kind == "mesh":
            assert s.vertices is not None and s.faces is not None
            T = s.pose.matrix()
            v = (s.vertices @ T[:3, :3].T + T[:3, 3]) @ R.T + np.asarray(t)
            out.append(Shape.mesh(v, s.faces))
        else:
            T = s.pose.matrix()
            out.append(Shape(s.kind, s.size, Pose.of(R @ T[:3, 3] + np.asarray(t), matrix_to_quat(R @ T[:3, :3]))))
    return out


def lying(shapes: list[Shape], radius: float) -> list[Shape]:
    """A body of revolution about z, laid on its side: its axis along x, resting at height 0."""
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # z -> x
    return _transform(shapes, R, (0.0, 0.0, radius))


def tapered_bottle() -> list[Shape]:
    return list(_tapered_bottle())


@cache
def _tapered_bottle() -> list[Shape]:
    """A glass bottle tapering from an 8 cm base to a 5.4 cm shoulder, then a neck: 26 cm."""
    return revolution([(0.040, 0.0), (0.040, 0.01), (0.027, 0.18), (0.016, 0.205), (0.013, 0.23), (0.013, 0.26)])


def wine_bottle() -> list[Shape]:
    return list(_wine_bottle())


@cache
def _wine_bottle() -> list[Shape]:
    """A 0.75 l wine bottle: a 7.4 cm cylinder to 19 cm, a rounded shoulder, a 3 cm neck to 30 cm."""
    return revolution(
        [(0.036, 0.0), (0.037, 0.005), (0.037, 0.19), (0.033, 0.21), (0.022, 0.225), (0.015, 0.24), (0.015, 0.30)]
    )


def food_can() -> list[Shape]:
    return list(_food_can())


@cache
def _food_can() -> list[Shape]:
    """A 400 g food can, 7.6 x 11 cm, its rims a little wider than its seams."""
    return revolution([(0.0365, 0.0), (0.038, 0.004), (0.038, 0.106), (0.0365, 0.11)])


def mug() -> list[Shape]:
    return list(_mug())


@cache
def _mug() -> list[Shape]:
    """A mug, 8.2 x 9.5 cm, with a C-shaped handle reaching 3.2 cm out on +x."""
    body = revolution([(0.038, 0.0), (0.041, 0.008), (0.041, 0.095)])
    t, w = 0.008, 0.006  # handle bar thickness (radial and vertical), half width
    x0, x1 = 0.041, 0.041 + 0.032
    handle = [
        _box((x0, -w, 0.070), (x1, w, 0.070 + t)),
        _box((x1 - t, -w, 0.025 + t), (x1, w, 0.070)),
        _box((x0, -w, 0.025), (x1, w, 0.025 + t)),
    ]
    return body + handle


def gable_carton() -> list[Shape]:
    return list(_gable_carton())


@cache
def _gable_carton() -> list[Shape]:
    """A 1 l gable-top milk carton: a 7 x 7 x 19.5 cm box, a 3.5 cm roof along y and a 1 cm fin."""
    h, a, roof, fin = 0.195, 0.035, 0.035, 0.010
    v, f = _hull(
        np.array([[-a, -a, h], [a, -a, h], [a, a, h], [-a, a, h], [0.0, -a, h + roof], [0.0, a, h + roof]], dtype=float)
    )
    return [_box((-a, -a, 0.0), (a, a, h)), Shape.mesh(v, f), _box((-0.002, -a, h + roof), (0.002, a, h + roof + fin))]


def cereal_box(upright: bool = True) -> list[Shape]:
    """A 375 g cereal box, 19 x 7 x 28 cm, standing (or lying on its broad face)."""
    return (
        [_box((-0.095, -0.035, 0.0), (0.095, 0.035, 0.28))]
        if upright
        else [_box((-0.14, -0.095, 0.0), (0.14, 0.095, 0.07))]
    )


def bread_loaf(rng: np.random.Generator) -> list[Shape]:
    """A domed sandwich loaf, about 24 x 11 x 10 cm, its crust a little irregular (seeded)."""
    u, w = np.meshgrid(np.linspace(-1, 1, 13), np.linspace(0, np.pi, 9))
    lx, ly, hz = 0.12 * rng.uniform(0.95, 1.05), 0.055 * rng.uniform(0.95, 1.05), 0.10 * rng.uniform(0.9, 1.05)
    # cross-section: a flat-bottomed dome; along the loaf the ends are rounded
    ends = np.sqrt(np.clip(1 - np.abs(u) ** 6, 0, 1))
    y = ly * np.cos(w) * (0.85 + 0.15 * ends)
    z = hz * (0.35 + 0.65 * np.sin(w) ** 0.6) * (0.6 + 0.4 * ends)
    x = lx * u
    pts = np.c_[x.ravel(), y.ravel(), z.ravel()]
    pts[:, 2] *= 1 + 0.04 * rng.standard_normal(len(pts))
    base = np.c_[lx * u[0] * 0.97, np.full(13, ly * 0.9), np.zeros(13)]
    pts = np.concatenate([pts, base, base * [1, -1, 1]])
    pts[:, 2] = np.maximum(pts[:, 2], 0.0)
    v, f = _hull(pts)
    return [Shape.mesh(v, f)]


def lemon(rng: np.random.Generator) -> list[Shape]:
    """A lemon lying on its side: an ellipsoid about 7.5 x 5.6 cm with a tip at each end (seeded)."""
    a, b = 0.030 * rng.uniform(0.95, 1.05), 0.028 * rng.uniform(0.95, 1.05)
    th, ph = np.meshgrid(np.linspace(0, np.pi, 13), np.linspace(0, 2 * np.pi, 20, endpoint=False))
    pts = np.c_[(a * np.cos(th)).ravel(), (b * np.sin(th) * np.cos(ph)).ravel(), (b * np.sin(th) * np.sin(ph)).ravel()]
    pts = np.concatenate([pts, [[a + 0.008, 0, 0], [-a - 0.007, 0, 0]]])
    v, f = _hull(pts + [0.0, 0.0, b])
    return [Shape.mesh(v, f)]


# ----------------------------------------------------------------------------- the family


@dataclass(frozen=True)
class HouseholdKind:
    """One kind of object of the family: label (a label-table category or synonym), parts, mass,
    friction, risk level and color."""

    name: str
    label: str
    parts: Callable[[np.random.Generator], list[Shape]]
    mass: float  # kg
    friction: float
    risk_level: int
    rgba: tuple[float, float, float, float]


KINDS: tuple[HouseholdKind, ...] = (
    HouseholdKind("tapered bottle", "glass bottle", lambda r: tapered_bottle(), 0.9, 0.4, 3, (0.25, 0.55, 0.35, 1)),
    HouseholdKind("wine bottle", "wine bottle", lambda r: wine_bottle(), 1.25, 0.4, 3, (0.35, 0.12, 0.2, 1)),
    HouseholdKind(
        "lying wine bottle", "wine bottle", lambda r: lying(wine_bottle(), 0.037), 1.25, 0.4, 3, (0.45, 0.2, 0.1, 1)
    ),
    HouseholdKind("food can", "food can", lambda r: food_can(), 0.40, 0.45, 1, (0.7, 0.7, 0.72, 1)),
    HouseholdKind("lying food can", "soup can", lambda r: lying(food_can(), 0.038), 0.40, 0.45, 1, (0.8, 0.45, 0.2, 1)),
    HouseholdKind("mug", "mug", lambda r: mug(), 0.35, 0.6, 2, (0.2, 0.45, 0.75, 1)),
    HouseholdKind("milk carton", "milk carton", lambda r: gable_carton(), 1.06, 0.5, 2, (0.95, 0.95, 0.95, 1)),
    HouseholdKind("cereal box", "cereal box", lambda r: cereal_box(True), 0.43, 0.55, 1, (0.9, 0.75, 0.15, 1)),
    HouseholdKind("lying cereal box", "cereal box", lambda r: cereal_box(False), 0.43, 0.55, 1, (0.85, 0.3, 0.25, 1)),
    HouseholdKind("bread", "bread loaf", bread_loaf, 0.50, 0.7, 1, (0.8, 0.6, 0.35, 1)),
    HouseholdKind("lemon", "lemon", lemon, 0.10, 0.6, 1, (0.95, 0.9, 0.2, 1)),
)


def kind(name: str) -> HouseholdKind:
    for k in KINDS:
        if k.name == name:
            return k
    raise KeyError(f"unknown household kind {name!r}; known: {[k.name for k in KINDS]}")


def parts_volume(shapes: Sequence[Shape]) -> float:
    """Volume of a union of non-overlapping convex parts."""
    return float(sum(s.volume() for s in shapes))


def household_object(
    name: str, k: HouseholdKind, x: float, y: float, yaw: float, rng: np.random.Generator
) -> MovableObject:
    """An object of kind ``k`` standing on the table at (x, y), turned by ``yaw``; its frame at the center of
    its bounding box (in the object's own axes)."""
    parts = k.parts(rng)
    pts = np.concatenate([s.local_vertices() for s in parts])
    center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    parts = _transform(parts, np.eye(3), -center)
    return MovableObject(
        name=name,
        label=k.label,
        shapes=parts,
        pose=Pose.of((x, y, TABLE_TOP_Z + center[2]), yaw_quat(yaw)),
        mass=k.mass,
        friction=k.friction,
        risk_level=k.risk_level,
        rgba=k.rgba,
    )


def center_of_mass(shapes: Sequence[Shape]) -> np.ndarray:
    """Center of mass (uniform density) of a union of non-overlapping convex parts, in their frame."""
    import trimesh

    total, acc = 0.0, np.zeros(3)
    for s in shapes:
        T = s.pose.matrix()
        if s.kind == "mesh":
            m = trimesh.Trimesh(s.vertices, s.faces, process=False).convex_hull
            c, vol = np.asarray(m.center_mass) @ T[:3, :3].T + T[:3, 3], float(m.volume)
        else:
            c, vol = T[:3, 3], s.volume()
        total += vol
        acc += vol * c
    return acc / total


def footprint(shapes: Sequence[Shape], yaw: float = 0.0) -> np.ndarray:
    """Convex hull (xy, counter-clockwise) of the parts seen from above, turned by ``yaw``."""
    from scipy.spatial import ConvexHull

    pts = np.concatenate([s.local_vertices() for s in shapes])[:, :2]
    c, s_ = np.cos(yaw), np.sin(yaw)
    pts = pts @ np.array([[c, -s_], [s_, c]]).T
    return pts[ConvexHull(pts).vertices]


def _polygon_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Distance between two convex polygons; negative (-1) when they overlap."""

    def separated(p: np.ndarray, q: np.ndarray) -> bool:
        for i in range(len(p)):
            e = p[(i + 1) % len(p)] - p[i]
            n = np.array([e[1], -e[0]])
            if ((q - p[i]) @ n).min() > 0:
                return True
        return False

    if not (separated(a, b) or separated(b, a)):
        return -1.0

    def point_edges(p: np.ndarray, q: np.ndarray) -> float:
        q0, q1 = q, np.roll(q, -1, axis=0)
        d = q1 - q0
        t = np.clip(((p[:, None, :] - q0[None]) * d[None]).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0, 1)
        closest = q0[None] + t[..., None] * d[None]
        return float(np.linalg.norm(p[:, None, :] - closest, axis=-1).min())

    return min(point_edges(a, b), point_edges(b, a))


def _min_gap(f: np.ndarray, feet: Sequence[np.ndarray], enough: float = 0.03) -> float:
    """Smallest gap between footprint ``f`` and ``feet`` (``enough`` when all are at least that far)."""
    c, r = f.mean(axis=0), np.linalg.norm(f - f.mean(axis=0), axis=1).max()
    out = enough
    for g in feet:
        cg = g.mean(axis=0)
        if np.linalg.norm(c - cg) - r - np.linalg.norm(g - cg, axis=1).max() >= out:
            continue
        out = min(out, _polygon_gap(f, g))
    return out


GAP = (0.005, 0.02)  # m, gaps between neighbours' footprints
REGION = (0.40, 0.80, -0.30, 0.30)  # x0, x1, y0, y1 of the table area the objects stand in


def household_instance(seed: int, n_objects: int | None = None) -> Scene:
    """Household family: 8-12 objects of ``KINDS`` (each kind at most twice), upright and lying,
    packed ``GAP`` apart (footprint to footprint) by seeded rejection sampling, the first one the goal."""
    rng = np.random.default_rng(30_000 + seed)
    n = int(rng.integers(8, 13)) if n_objects is None else int(n_objects)
    objects: list[MovableObject] = []
    feet: list[np.ndarray] = []
    used: dict[str, int] = {}
    attempts = 0
    while len(objects) < n and attempts < 4000:
        attempts += 1
        k = KINDS[int(rng.integers(len(KINDS)))]
        if used.get(k.name, 0) >= 2:
            continue
        yaw = float(rng.uniform(-np.pi, np.pi))
        obj = household_object(f"{k.name.replace(' ', '_')}_{len(objects)}", k, 0.0, 0.0, yaw, rng)
        foot = footprint(obj.shapes, yaw)
        x0, x1, y0, y1 = REGION
        lo, hi = foot.min(axis=0), foot.max(axis=0)
        if hi[0] - lo[0] > x1 - x0 or hi[1] - lo[1] > y1 - y0:
            continue
        if objects:
            # next to the objects already placed: beside one of them, at a drawn gap
            j = int(rng.integers(len(objects)))
            ang = rng.uniform(-np.pi, np.pi)
            d = np.array([np.cos(ang), np.sin(ang)])
            base = objects[j].pose.p[:2]
            gap = rng.uniform(*GAP)
            p = None
            lo_s, hi_s = 0.0, 0.4
            if _min_gap(foot + base + hi_s * d, feet) >= gap:
                for _ in range(9):  # bisection: the first position along d at least ``gap`` from every footprint
                    mid = 0.5 * (lo_s + hi_s)
                    lo_s, hi_s = (lo_s, mid) if _min_gap(foot + base + mid * d, feet) >= gap else (mid, hi_s)
                p = base + hi_s * d
            if p is None:
                continue
        else:
            p = np.array([rng.uniform(0.58, 0.64), rng.uniform(-0.05, 0.05)])
        f = foot + p
        if f[:, 0].min() < x0 or f[:, 0].max() > x1 or f[:, 1].min() < y0 or f[:, 1].max() > y1:
            continue
        if feet and _min_gap(f, feet, GAP[1] + 0.01) > GAP[1] + 0.004:
            continue  # nothing within GAP of it: keep the clutter packed
        obj.pose = Pose.of((p[0], p[1], obj.pose.p[2]), obj.pose.q)
        objects.append(obj)
        feet.append(f)
        used[k.name] = used.get(k.name, 0) + 1
    if n_objects is not None and len(objects) < n:
        from casco_robot.errors import ConfigError

        raise ConfigError(f"household layout seed {seed}: only {len(objects)} of the {n} objects asked for fit")
    return Scene(
        name=f"household-{seed}",
        statics=table_statics(),
        objects=objects,
        q_start=tuple(Q_HOME.tolist()),
        goal=Goal.at_object(objects[0].name),
        workspace=Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)),
        metadata={"family": "household", "seed": seed},
    )


def _part_contains(shape: Shape, points: np.ndarray) -> np.ndarray:
    """Whether each point (body frame) lies inside one convex part."""
    T = shape.pose.matrix()
    local = (points - T[:3, 3]) @ T[:3, :3]
    if shape.kind == "box":
        return np.all(np.abs(local) <= np.asarray(shape.size), axis=1)
    if shape.kind == "cylinder":
        r, h = shape.size
        return (np.hypot(local[:, 0], local[:, 1]) <= r) & (np.abs(local[:, 2]) <= h)
    if shape.kind == "sphere":
        return np.linalg.norm(local, axis=1) <= shape.size[0]
    from scipy.spatial import Delaunay

    return Delaunay(np.asarray(shape.vertices)).find_simplex(local) >= 0
