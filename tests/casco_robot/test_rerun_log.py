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
