"""Log a whole run to Rerun (perception, planning, execution), then read the recording back.

    python examples/log_run_to_rerun.py [--out run.rrd] [--figure run.png] [--smoke]

The run is the demo's: a generated tabletop scene rendered by the simulated RGB-D camera,
perceived, rated with the label table, planned, and executed on the simulated robot in the
true world. Open the recording with ``rerun run.rrd``; docs/rerun.md says which entity is what
and which timeline to scrub. ``--figure`` draws some of the logged data, read back from the
file, with matplotlib. ``--smoke`` (or CASCO_EXAMPLES_SMOKE=1): small roadmap, short budget.
"""

import argparse
import os

import numpy as np
from rerun.chunk import RrdReader

from casco_app import PipelineOptions, TargetSpec, run_pipeline
from casco_robot import RerunLog, RerunTarget, read_rrd_entities, tabletop_instance
from execution import SimulatedBackend
from perception import SimulatedCamera
from perception.evaluation import tracking_observer
from planning import PlannerOptions, RoadmapParams, planner_search_options

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", default="run.rrd", help="recording to write (default run.rrd)")
parser.add_argument("--figure", help="also write a PNG of the logged camera frame, search bounds and object positions")
parser.add_argument("--smoke", action="store_true", default=os.environ.get("CASCO_EXAMPLES_SMOKE") == "1")
args = parser.parse_args()

true_scene = tabletop_instance(0, n_objects=6)
camera = SimulatedCamera(seed=0)  # looks at the table from (1.3, 0, 0.9) m; noisy 16-bit depth
frame = camera.render(true_scene)
roadmap = RoadmapParams(n_nodes=200, n_routes=8) if args.smoke else RoadmapParams()
options = PipelineOptions(
    target=TargetSpec(
        point=true_scene.objects[0].pose.position, standoff=0.02
    ),  # the perceived object nearest this point
    planner=PlannerOptions(roadmap=roadmap, search=planner_search_options(time_budget_s=20.0 if args.smoke else 300.0)),
    progress=False,
)


def make_backend(perceived):
    # The simulated robot acts in the true scene; the observer reports the perceived objects' motion.
    return SimulatedBackend(true_scene, observer=tracking_observer(perceived, true_scene))


with RerunLog(RerunTarget("save", args.out)) as log:  # RerunTarget("spawn") opens a viewer instead
    result = run_pipeline([frame], make_backend, options, log)
print(result.summary())

entities = read_rrd_entities(args.out)
print(f"\n{args.out}: {len(entities)} entities")
for entity, timelines in sorted(entities.items()):
    if not entity.startswith(("/world/robot/", "/perception/segments/")):  # one entity per robot geom / segment
        print(f"  {entity:<34} {', '.join(sorted(timelines)) or 'static'}")


def series(path, entity, column, timeline):
    """(timeline value, component value) rows of one logged entity, read back from the recording.
    Durations come back in ns; each stage's rows are on its own timeline (the start state on all three)."""
    rows = []
    for chunk in RrdReader(path).store().stream():
        if str(chunk.entity_path) == entity:
            batch = chunk.to_record_batch()
            rows += zip(batch.column(timeline).cast("int64").to_pylist(), batch.column(column).to_pylist())
    return sorted(rows, key=lambda r: r[0])


if args.figure:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.4))
    ax[0].imshow(frame.color)
    ax[0].set_title("camera/color  (timeline 'frame')")
    ax[0].axis("off")
    for name, style in (("lower_bound", "-"), ("upper_bound", "--")):
        rows = series(args.out, f"/search/{name}", "Scalars:scalars", "search")
        ax[1].step([r[0] for r in rows], [r[1][0] for r in rows], style, where="post", label=name)
    ax[1].set_xlabel("search iteration")
    ax[1].set_ylabel("pay-once risk")
    ax[1].set_title("search/lower_bound, upper_bound  (timeline 'search')")
    ax[1].legend()
    predicted = series(args.out, "/execution/predicted", "Points3D:positions", "time")
    observed = series(args.out, "/execution/observed", "Points3D:positions", "time")
    for k, ((_, p), (_, o)) in enumerate(zip(predicted, observed)):  # one pair per executed edge
        p, o = np.asarray(p), np.asarray(o)
        ax[2].plot(np.stack([p[:, 1], o[:, 1]]), np.stack([p[:, 0], o[:, 0]]), color="0.7", lw=0.8)
        ax[2].scatter(
            p[:, 1],
            p[:, 0],
            s=30,
            marker="o",
            facecolors="none",
            edgecolors="tab:blue",
            label="predicted" if k == 0 else None,
        )
        ax[2].scatter(o[:, 1], o[:, 0], s=30, marker="x", color="tab:orange", label="observed" if k == 0 else None)
    path = np.asarray(series(args.out, "/planning/path", "LineStrips3D:strips", "search")[-1][1][0])
    ax[2].plot(path[:, 1], path[:, 0], color="tab:pink", label="planning/path (TCP)")
    ax[2].set_xlabel("y (m)")
    ax[2].set_ylabel("x (m, away from the robot)")
    ax[2].invert_xaxis()
    ax[2].set_aspect("equal")
    ax[2].set_title("execution/predicted vs observed  (timeline 'time')")
    ax[2].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(args.figure, dpi=90)
    print(f"figure written to {args.figure}")
