"""Target safety: a requested target that was not perceived stops the run with one line listing what was."""

import json

import pytest

from casco_app.cli import main
from casco_app.pipeline import PipelineError, TargetSpec, distance_to_object
from casco_robot.scene import Goal, MovableObject, Pose, Scene, Shape


def _scene() -> Scene:
    can = MovableObject("soda_can_0", "soda can", [Shape.cylinder(0.033, 0.06)], Pose.of((0.60, 0.00, 0.06)), 0.35)
    mug = MovableObject("mug_1", "mug", [Shape.cylinder(0.04, 0.05)], Pose.of((0.60, 0.20, 0.05)), 0.3)
    book = MovableObject("book_2", "book", [Shape.box((0.07, 0.05, 0.02))], Pose.of((0.45, -0.15, 0.02)), 0.4)
    return Scene("t", [], [can, mug, book], (0.0,) * 7, Goal.joints((0.0,) * 7))


def test_point_on_a_body_picks_it_and_a_far_point_is_refused():
    s = _scene()
    assert distance_to_object(s.objects[2], (0.45 + 0.07 + 0.03, -0.15, 0.02)) == pytest.approx(0.03)
    assert distance_to_object(s.objects[0], (0.6, 0.0, 0.0)) == 0.0
    # 4 cm beyond the book's end face: within 5 cm of its body, though 11 cm from its center
    assert TargetSpec(point=(0.56, -0.15, 0.02)).choose(s) == "book_2"
    with pytest.raises(PipelineError) as e:
        TargetSpec(point=(1.0, 1.0, 1.0)).choose(s)
    msg = str(e.value)
    assert "\n" not in msg and "no perceived object within 5 cm of the target point (1.000, 1.000, 1.000)" in msg
    assert all(f"{n} (" in msg for n in ("soda_can_0", "mug_1", "book_2"))


def test_unperceived_name_and_label_are_refused_with_the_perceived_list():
    s = _scene()
    with pytest.raises(
        PipelineError,
        match=r"target 'wine_glass_9' was not perceived; perceived: soda_can_0 \(soda can\) at \(0.600, 0.000, 0.060\); mug_1",
    ):
        TargetSpec(name="wine_glass_9").choose(s)
    with pytest.raises(PipelineError, match=r"no perceived object has label 'glass bottle'; perceived: soda_can_0"):
        TargetSpec(label="glass bottle").choose(s)


def test_label_at_a_point_is_not_swapped_for_another_object_of_that_label_or_the_nearest_object():
    s = _scene()
    assert TargetSpec(label="mug", point=(0.6, 0.2, 0.05)).choose(s) == "mug_1"
    # the mug is where the point is, but the task asks for a soda can there: refuse, do not pick the mug
    with pytest.raises(
        PipelineError, match=r"no object labelled 'soda can' within 5 cm .* \(nearest: soda_can_0, 1[0-9].\d cm away\)"
    ):
        TargetSpec(label="soda can", point=(0.6, 0.2, 0.05)).choose(s)


def test_several_objects_and_no_choice_is_refused():
    with pytest.raises(PipelineError, match="several objects were perceived: say which one"):
        TargetSpec().choose(_scene())


def test_replay_honours_the_recordings_target_or_refuses(tmp_path, capsys):
    """A recording's task names its target (label at a point). Replay refuses when no object of
    that label was perceived there, instead of planning to whatever is nearest."""
    from casco_app.cli import demo_world
    from casco_robot.scenarios import CATEGORIES

    rec = tmp_path / "rec"
    assert main(["record", "--sim", "--seed", "2", "--objects", "4", "--out", str(rec)]) == 0
    task = json.loads((rec / "casco-task.json").read_text())
    truth, _ = demo_world(2, 4)
    assert task["target_label"] == truth.objects[0].label and task["expected_objects"] == 4
    plan = tmp_path / "plan.json"
    small = [
        "--nodes",
        "300",
        "--routes",
        "5",
        "--budget",
        "60",
        "--quiet",
        "--rerun",
        "off",
        "--cache-dir",
        str(tmp_path / "cache"),
    ]
    assert main(["run", "--recording", str(rec), "--plan-only", "--save-plan", str(plan), *small]) == 0
    doc = json.loads(plan.read_text())
    assert doc["target"].startswith(truth.objects[0].label.replace(" ", "_"))
    absent = next(c.label for c in CATEGORIES if c.label not in {o.label for o in truth.objects})
    (rec / "casco-task.json").write_text(json.dumps({**task, "target_label": absent}))
    capsys.readouterr()
    rc = main(["run", "--recording", str(rec), "--plan-only", *small])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert err[0].startswith(f"casco-robot: error: no perceived object has label {absent!r}; perceived: ")
