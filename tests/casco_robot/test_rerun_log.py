import numpy as np
import pytest

from casco_robot.errors import ConfigError
from casco_robot.rerun_log import RerunLog, RerunTarget, read_rrd_entities
from casco_robot.robot import Q_HOME, default_robot
from casco_robot.scenarios import tabletop


def test_saved_recording_has_entities_on_their_timelines(tmp_path):
    scene = tabletop(seed=0, n_objects=3)
    path = tmp_path / "run.rrd"
    with RerunLog(RerunTarget("save", str(path))) as log:
        log.log_scene(scene)
        log.log_search(3, states=12, rollouts=4, lower_bound=1.0, upper_bound=np.inf)
        log.at_time(0.5)
        log.log_robot(default_robot(), Q_HOME)
        log.log_event(0.7, "replanned: observed arrangement 3.1 cm from prediction")
    ent = read_rrd_entities(path)
    assert "search" in ent["/search/states"] and "search" in ent["/search/lower_bound"]
    assert "/search/upper_bound" not in ent  # no solution yet: nothing plotted
    assert "time" in ent["/world/robot/panda_link7_0"]
    assert "time" in ent["/execution/events"]
    for o in scene.objects:
        assert f"/world/objects/{o.name}" in ent
    assert "/world/statics/table" in ent


def test_off_logs_nothing_and_bad_target_is_named():
    log = RerunLog(RerunTarget.parse(None))
    assert not log.enabled
    log.log_search(1, 1, 1, 0.0, 1.0)  # a no-op, not an error
    assert RerunTarget.parse("save out/x.rrd") == RerunTarget("save", "out/x.rrd")
    with pytest.raises(ConfigError, match="'save'"):
        RerunTarget.parse("save")


def _blueprint_views(path) -> dict[str, tuple[str, list[str]]]:
    """Class of each view of the recording's blueprint -> (its origin, its content queries)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    (entry,) = reader.blueprints()
    rows: dict[str, dict[str, list]] = {}
    for chunk in reader.store(store=entry).stream():
        ent = str(chunk.entity_path)
        if ent.startswith("/view/"):
            batch = chunk.to_record_batch()
            cols = {n: batch.column(n).to_pylist()[-1] for n in batch.schema.names if ":" in n}
            rows.setdefault(ent.removesuffix("/ViewContents"), {}).update(cols)
    return {
        r["ViewBlueprint:class_identifier"][0]: (r["ViewBlueprint:space_origin"][0], r.get("ViewContents:query", []))
        for r in rows.values()
        if "ViewBlueprint:class_identifier" in r
    }


def test_a_saved_recording_opens_to_the_default_blueprint(tmp_path):
    path = tmp_path / "run.rrd"
    with RerunLog(RerunTarget("save", str(path))) as log:
        log.log_search(1, states=2, rollouts=1, lower_bound=0.0, upper_bound=1.0)
    views = _blueprint_views(path)
    assert set(views) == {"3D", "2D", "TimeSeries", "TextLog"}  # scene, camera image, search bounds, events
    assert views["3D"][0] == "/" and views["2D"][0] == "camera"
    assert views["TimeSeries"] == ("search", ["+ $origin/lower_bound", "+ $origin/upper_bound"])
    assert views["TextLog"][0] == "execution" and "+ $origin/events" in views["TextLog"][1]


def test_each_stage_logs_on_its_own_timeline_and_the_start_on_all_three(tmp_path):
    scene = tabletop(seed=0, n_objects=3)
    path = tmp_path / "run.rrd"
    with RerunLog(RerunTarget("save", str(path))) as log:
        log.log_points(4, np.zeros((5, 3)))  # perception: frame 4
        log.log_scene(scene)  # the perceived arrangement: where search and execution start
        log.log_search(9, states=12, rollouts=4, lower_bound=1.0, upper_bound=2.0)
        log.log_arrangement(scene.arrangement())  # predicted after an edge, on search
        log.at_time(0.5)
        log.log_robot(default_robot(), Q_HOME)  # its first pose is its start pose
        log.log_event(0.7, "replanned")
    ent = {k: v - {"log_time"} for k, v in read_rrd_entities(path).items()}
    assert ent["/perception/points"] == {"frame"}
    assert ent["/search/lower_bound"] == {"search"}  # not frame 4
    assert ent["/execution/events"] == {"time"}  # neither frame 4 nor search 9
    for o in scene.objects:
        assert ent[f"/world/objects/{o.name}"] == {"frame", "search", "time"}
    assert ent["/world/robot/panda_link7_0"] == {"frame", "search", "time"}

    assert _values(path, "/execution/events", "time") == [700_000_000]  # 0.7 s in ns
    assert _values(path, "/world/robot/panda_link7_0", "search") == [0]  # the start, not the last iteration
    assert _values(path, "/world/robot/panda_link7_0", "time") == [0, 500_000_000]
    assert _values(path, f"/world/objects/{scene.objects[0].name}", "search") == [0, 9]


def _values(path, entity: str, timeline: str) -> list[int]:
    """The ``timeline`` values of the rows of ``entity`` that are on it (durations in ns), sorted."""
    from rerun.chunk import RrdReader

    out: list[int] = []
    for chunk in RrdReader(str(path)).store().stream():
        if str(chunk.entity_path) == entity and timeline in chunk.timeline_names:
            out += chunk.to_record_batch().column(timeline).cast("int64").to_pylist()
    return sorted(v for v in out if v is not None)
