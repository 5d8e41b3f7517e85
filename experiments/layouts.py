"""Top views of benchmark layouts: every object's footprint coloured by risk level, the cascade pair and the free side marked.

python -m experiments.layouts --family tabletop shelf --seeds 0 1 2 3 --out docs/benchmark_layouts.png
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from casco_robot.geometry import quat_to_matrix
from casco_robot.scenarios import FAMILIES, category, footprint_radius

LEVEL_COLORS = ("#4daf4a", "#a6d854", "#ffd92f", "#fc8d62", "#e41a1c")  # levels 0..4


def plot_layouts(families: Sequence[str], seeds: Sequence[int], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Patch, Polygon

    fig, axes = plt.subplots(len(families), len(seeds), figsize=(3.2 * len(seeds), 3.4 * len(families)), squeeze=False)
    for i, fam in enumerate(families):
        for j, seed in enumerate(seeds):
            ax = axes[i][j]
            sc = FAMILIES[fam](seed)
            st = sc.metadata.get("structure", {})
            for k, o in enumerate(sc.objects):
                cat = category(o.label)
                x, y = o.pose.position[:2]
                assert o.risk_level is not None, "benchmark scenes carry their risk levels"
                color = LEVEL_COLORS[o.risk_level]
                patch: Patch
                if cat.kind == "box":
                    R = quat_to_matrix(np.asarray(o.pose.quaternion))[:2, :2]
                    hx, hy = cat.size[0], cat.size[1]
                    corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]) @ R.T + [x, y]
                    patch = Polygon(corners, closed=True, fc=color, ec="k", lw=0.6)
                else:
                    patch = Circle((x, y), footprint_radius(cat), fc=color, ec="k", lw=0.6)
                ax.add_patch(patch)
                mark = (
                    "T"
                    if k == 0
                    else (
                        "c"
                        if o.name == st.get("cascade_front")
                        else "C"
                        if o.name == st.get("cascade_behind")
                        else "f"
                        if o.name == st.get("free_front")
                        else ""
                    )
                )
                ax.text(
                    x,
                    y,
                    mark or str(o.risk_level),
                    ha="center",
                    va="center",
                    fontsize=7,
                    weight="bold" if mark else None,
                    clip_on=True,
                )
            t = np.asarray(sc.objects[0].pose.position[:2])
            ax.annotate(
                "",
                xy=t - 0.09 * t / np.linalg.norm(t),
                xytext=t - 0.22 * t / np.linalg.norm(t),
                arrowprops=dict(arrowstyle="->", color="0.4"),
            )
            ax.set_aspect("equal")
            ax.set_xlim(t[0] - 0.3, t[0] + 0.2)
            ax.set_ylim(t[1] - 0.3, t[1] + 0.3)
            ax.set_title(f"{fam} {seed}", fontsize=9)
            ax.tick_params(labelsize=6)
    fig.suptitle(
        "T target, c cheap object in front of C (level 3-4) on the cascade side, f free side; number = risk level; arrow = from the robot",
        fontsize=8,
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--family", nargs="+", default=["tabletop", "shelf"], choices=sorted(FAMILIES))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3])
    p.add_argument("--out", default="docs/benchmark_layouts.png")
    a = p.parse_args(argv)
    print(plot_layouts(a.family, a.seeds, Path(a.out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
