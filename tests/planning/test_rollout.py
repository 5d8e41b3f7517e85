"""The MuJoCo transition model on hand-built scenes: the TCP (pointing down, hand across the motion)
moves along a line at table height through objects, on IK-chosen roadmap vertices."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from casco_robot.errors import ConfigError
from casco_robot.robot import Q_HOME, default_robot
from casco_robot.robot_settings import RobotSettings
from casco_robot.scenarios import category, make_object, table_statics
from casco_robot.scene import Arrangement, Goal, Pose, Scene, Shape, StaticObstacle, Workspace
from planning.rollout import MujocoTransitionModel, RolloutError, RolloutOptions
from planning.transition import FAILURE_REASONS, TransitionModel

X_LINE = 0.5  # the TCP moves along y at this x
Z_PUSH = 0.02  # TCP height: fingertips 2 cm above the table top, below every object's top


def tcp_down(p) -> np.ndarray:
    """TCP pose pointing down with the fingers spread along x, so the hand is narrow along y."""
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = p
    return T


def line_configs(ys, x=X_LINE, z=Z_PUSH) -> np.ndarray:
    """IK configurations with the TCP at (x, y, z) for each y, each seeded by the previous one."""
    rob = default_robot()
    out, prev = [], Q_HOME
    for y in ys:
        q = rob.ik(tcp_down((x, y, z)), seeds=[prev])
        out.append(q)
        prev = q
    return np.array(out)


def scene_of(objects, statics=None, workspace=None) -> Scene:
    return Scene(
        "hand-built",
        table_statics() if statics is None else statics,
        objects,
        tuple(Q_HOME.tolist()),
        Goal.joints(Q_HOME),
        workspace=workspace or Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)),
    )


def gap_to(model: MujocoTransitionModel, q, obj: int, x: Arrangement) -> float:
    """Signed distance between the robot at q and object ``obj`` at x (MuJoCo's collision shapes)."""
    m, d = model.model, mujoco.MjData(model.model)
    model.world.set_arrangement(d, x)
    d.qpos[:7] = q
    mujoco.mj_kinematics(m, d)
    og = np.nonzero(model.world.geom_object == obj)[0]
    return min(mujoco.mj_geomDistance(m, d, int(g), int(o), 1.0, None) for g in model.sweep.robot_geoms for o in og)


def box_and_glass():
    box = make_object("box", category("cardboard box"), X_LINE, -0.05)
    glass = make_object("glass", category("mug"), X_LINE, 0.03)
    glass.label = "glass"
    return scene_of([box, glass])


def test_protocol_and_bad_input():
    sc = box_and_glass()
    tm = MujocoTransitionModel(sc, line_configs([-0.2, -0.15]))
    assert isinstance(tm, TransitionModel) and tm.num_objects == 2
    with pytest.raises(RolloutError, match="outside 0..1"):
        tm.simulate(sc.arrangement(), (0, 2))
    with pytest.raises(RolloutError, match="1 poses but the scene has 2"):
        tm.simulate(Arrangement(np.zeros((1, 3)), [[1.0, 0, 0, 0]]), (0, 1))
    with pytest.raises(RolloutError, match=r"shape \(N, 7\)"):
        MujocoTransitionModel(sc, np.zeros((3, 6)))
    with pytest.raises(ConfigError, match="speed_factor must lie in"):  # the robot section checks its own
        MujocoTransitionModel(sc, line_configs([-0.2]), RolloutOptions(robot=RobotSettings(speed_factor=1.5)))


def test_push_box_into_glass_box_direct_glass_cascade():
    sc = box_and_glass()
    tm = MujocoTransitionModel(sc, line_configs([-0.15, -0.09]))
    x0 = sc.arrangement()
    tr = tm.simulate(x0, (0, 1))
    assert tr.ok and tr.simulated, tr.detail
    assert tr.direct == 0b01 and tr.cascade == 0b10
    dp, _ = tr.arrangement.deviation(x0)
    assert dp[0] > 0.01 and dp[1] > 0.01  # both really moved beyond the 1 cm tolerance
    assert tr.arrangement.positions[1, 1] > x0.positions[1, 1]  # the glass was pushed along +y
    assert tm.stats.rollouts == 1 and tm.stats.physics_steps > 0


def test_sweep_past_everything_empty_sets_bit_equal_arrangement():
    objs = [
        make_object(f"o{i}", category(c), X_LINE + 0.19, y)
        for i, (c, y) in enumerate([("cardboard box", -0.15), ("mug", 0.0), ("soda can", 0.12)])
    ]
    sc = scene_of(objs)
    V = line_configs([-0.2, -0.05, 0.1, 0.2])  # passes 4-8 cm from every object
    x0 = sc.arrangement()
    full = MujocoTransitionModel(sc, V, RolloutOptions(shortcut=False))
    fast = MujocoTransitionModel(sc, V)
    x = x0
    for e in [(0, 1), (1, 2), (2, 3)]:
        tr = full.simulate(x, e)
        assert tr.ok and tr.simulated and tr.direct == 0 and tr.cascade == 0
        assert tr.arrangement.key == x0.key
        assert np.array_equal(tr.arrangement.positions, x0.positions) and np.array_equal(
            tr.arrangement.quaternions, x0.quaternions
        )
        x = tr.arrangement
        sc_tr = fast.simulate(x0, e)
        assert not sc_tr.simulated and sc_tr.arrangement is x0 and sc_tr.displaced == 0
    assert full.stats.rollouts == 3 and fast.stats.rollouts == 0 and fast.stats.shortcuts == 3


def test_push_against_wall_is_blocked():
    box = make_object("box", category("cardboard box"), X_LINE, 0.03)  # spans y -0.005 .. 0.065
    wall = StaticObstacle("wall", [Shape.box((0.05, 0.01, 0.06))], Pose.of((X_LINE, 0.085, 0.06)))
    sc = scene_of([box], statics=table_statics() + [wall])
    tm = MujocoTransitionModel(sc, line_configs([-0.1, -0.03, 0.04]))
    tr = tm.simulate(sc.arrangement(), (0, 1))
    assert tr.ok and tr.displaced == 0  # first edge: up to the box
    tr2 = tm.simulate(tr.arrangement, (1, 2))  # second: would push it 7 cm, the wall allows 1 cm
    assert tr2.failure == "blocked" and tr2.arrangement is None
    assert "deviation" in tr2.detail
    assert tm.stats.failures == {"blocked": 1}


def test_displacing_a_never_disturb_object_fails():
    box = make_object("box", category("cardboard box"), X_LINE, -0.05)
    box.never_disturb = True
    sc = scene_of([box])
    tm = MujocoTransitionModel(sc, line_configs([-0.15, -0.09]))
    tr = tm.simulate(sc.arrangement(), (0, 1))
    assert tr.failure == "never_disturb" and "'box'" in tr.detail


def test_displacing_the_goal_target_fails():
    # the box is the goal's target: pushing it out of tolerance fails the edge; the same push with a
    # joint goal is a displacement
    sc = box_and_glass()
    edge_configs = line_configs([-0.15, -0.09])
    free = MujocoTransitionModel(sc, edge_configs).simulate(sc.arrangement(), (0, 1))
    assert free.ok and free.direct == 0b01
    sc = replace(sc, goal=Goal.at_object("box"))
    tr = MujocoTransitionModel(sc, edge_configs).simulate(sc.arrangement(), (0, 1))
    assert tr.failure == "target_displaced" and "'box'" in tr.detail and tr.arrangement is None
    assert "target_displaced" in FAILURE_REASONS


def test_pushing_an_object_off_the_table_fails():
    box = make_object("box", category("cardboard box"), X_LINE, 0.43)  # table edge at y = 0.5
    sc = scene_of([box])
    tm = MujocoTransitionModel(sc, line_configs([0.33, 0.39, 0.45, 0.5]))
    x = sc.arrangement()
    outcomes = []
    for e in [(0, 1), (1, 2), (2, 3)]:
        tr = tm.simulate(x, e)
        outcomes.append(tr.failure)
        if not tr.ok:
            break
        x = tr.arrangement
    assert outcomes[-1] == "fell_off_support", outcomes


def test_creeping_6mm_per_edge_is_displaced_on_the_second_edge():
    box = make_object("box", category("cardboard box"), X_LINE, -0.05)
    sc = scene_of([box])
    x0 = sc.arrangement()
    probe = MujocoTransitionModel(sc, line_configs([-0.15]))
    # TCP y at first contact: the hand moves along y, so the gap shrinks 1:1 with the TCP's y
    y_touch = -0.15 + gap_to(probe, probe.vertex_configs[0], 0, x0)
    V = line_configs([-0.15, y_touch + 0.0095, y_touch + 0.019])  # ~3 mm of each 9.5 mm go into contact compliance
    tm = MujocoTransitionModel(sc, V)
    tr1 = tm.simulate(x0, (0, 1))
    assert tr1.ok and tr1.displaced == 0, tr1
    d1 = float(tr1.arrangement.deviation(x0)[0][0])
    assert 0.004 < d1 < 0.0095  # crept, below the 1 cm tolerance: not displaced, but its new pose is kept
    tr2 = tm.simulate(tr1.arrangement, (1, 2))
    d2_edge = float(tr2.arrangement.deviation(tr1.arrangement)[0][0])
    d2 = float(tr2.arrangement.deviation(x0)[0][0])
    assert 0.004 < d2_edge < 0.0095 and d2 > 0.01  # this edge alone moved it < 1 cm; from the episode start > 1 cm
    assert tr2.ok and tr2.direct == 0b1 and tr2.cascade == 0


def test_already_displaced_object_lying_still_is_not_reported_again():
    # a flat book slides where a tall box pushed low tips onto the hand (and falls back when it retreats)
    sc = scene_of(
        [make_object("book", category("book"), X_LINE, -0.06), make_object("can", category("soda can"), X_LINE, 0.03)]
    )
    tm = MujocoTransitionModel(sc, line_configs([-0.15, -0.09, -0.2]), RolloutOptions(shortcut=False))
    tr = tm.simulate(sc.arrangement(), (0, 1))
    assert tr.displaced == 0b11
    back = tm.simulate(tr.arrangement, (1, 2))  # the arm retreats: both stay out of tolerance but lie still
    assert back.ok and back.displaced == 0
    assert back.arrangement.key == tr.arrangement.key


def test_already_displaced_object_is_reported_again_only_when_moved_out_of_tolerance_of_its_edge_start():
    sc = scene_of([make_object("book", category("book"), X_LINE, -0.06)])
    tm = MujocoTransitionModel(sc, line_configs([-0.15, -0.09, -0.084, -0.05]), RolloutOptions(shortcut=False))
    tr = tm.simulate(sc.arrangement(), (0, 1))
    assert tr.direct == 1  # pushed 2.8 cm: out of tolerance of X0
    nudged = tm.simulate(tr.arrangement, (1, 2))  # pushed 6 mm more: moved, but within tolerance of its edge start
    shift = np.linalg.norm(nudged.arrangement.positions[0] - tr.arrangement.positions[0])
    assert 0.003 < shift < 0.01 and nudged.ok and nudged.displaced == 0
    pushed = tm.simulate(tr.arrangement, (1, 3))  # pushed 4 cm more: displaced again on this edge
    assert np.linalg.norm(pushed.arrangement.positions[0] - tr.arrangement.positions[0]) > 0.01
    assert pushed.direct == 1 and pushed.cascade == 0


def test_ensemble_verdict_is_the_union_of_nudged_rollouts_and_deterministic():
    from planning.rollout import nudge_arrangement, random_nudge

    sc = box_and_glass()
    V = line_configs([-0.15, -0.09, -0.05])
    x0 = sc.arrangement()
    # full rollouts (the ensemble's wider margin would start a free-prefix skip elsewhere)
    ens = MujocoTransitionModel(sc, V, RolloutOptions(shortcut=False, skip_free_prefix=False, ensemble=3))
    tr = ens.simulate(x0, (0, 2))
    assert ens.stats.rollouts == 3  # every member is a physics rollout, counted
    again = MujocoTransitionModel(sc, V, ens.options).simulate(x0, (0, 2))
    assert (again.direct, again.cascade, again.failure) == (tr.direct, tr.cascade, tr.failure)
    assert again.arrangement.key == tr.arrangement.key
    # the members, rolled out one by one with the same seeded nudges
    single = MujocoTransitionModel(sc, V, RolloutOptions(shortcut=False, skip_free_prefix=False))
    rng = np.random.default_rng(zlib_seed(x0, (0, 2)))
    members = [single.simulate(x0, (0, 2))]
    for _ in range(2):
        members.append(single.simulate(nudge_arrangement(x0, *random_nudge(2, 0.001, np.radians(1.0), rng)), (0, 2)))
    assert all(m.ok for m in members) and tr.ok
    direct = members[0].direct | members[1].direct | members[2].direct
    assert (
        tr.direct == direct and tr.cascade == (members[0].cascade | members[1].cascade | members[2].cascade) & ~direct
    )
    assert tr.arrangement.key == members[0].arrangement.key  # X' of the unnudged member
    assert tr.peak_force == max(m.peak_force for m in members)
    # the "mode" vote: the most frequent member verdict, X' from a member that gave it
    mode = MujocoTransitionModel(sc, V, replace(ens.options, ensemble_vote="mode")).simulate(x0, (0, 2))
    votes = [(m.direct, m.cascade, m.failure) for m in members]
    best = max(votes, key=votes.count)
    assert (mode.direct, mode.cascade, mode.failure) == best
    if votes[0] == best:  # the unnudged member gave it: its X' exactly
        assert mode.arrangement.key == members[0].arrangement.key
    with pytest.raises(RolloutError, match="ensemble_vote must be 'union' or 'mode'"):
        RolloutOptions(ensemble_vote="max").validate()
    # two rollout threads run the members of one verdict (and of a batch): the same bytes
    with MujocoTransitionModel(sc, V, replace(ens.options, workers=2)) as par:
        one = par.simulate(x0, (0, 2))
        batch = par.simulate_batch([(x0, (0, 2)), (x0, (1, 2))])
        assert par.stats.rollouts == 9
    serial_b = ens.simulate(x0, (1, 2))
    for a, b in ((one, tr), (batch[0], tr), (batch[1], serial_b)):
        assert (a.direct, a.cascade, a.failure, a.peak_force) == (b.direct, b.cascade, b.failure, b.peak_force)
        assert a.arrangement.positions.tobytes() == b.arrangement.positions.tobytes()
    # the shortcut and the certain labels widen by the nudge's reach, so they hold for every member
    assert ens.shortcut_margin > single.shortcut_margin + 0.001
    with pytest.raises(RolloutError, match="ensemble must be an integer >= 1"):
        RolloutOptions(ensemble=0).validate()


def zlib_seed(x, edge) -> int:
    import zlib

    return zlib.crc32(x.key + np.asarray(edge, dtype="<i8").tobytes())


def test_determinism_50_repeats_and_batch_equals_serial():
    sc = box_and_glass()
    V = line_configs([-0.15, -0.09, -0.05])
    tm = MujocoTransitionModel(sc, V)
    x0 = sc.arrangement()
    ref = tm.simulate(x0, (0, 1))
    assert ref.simulated
    for _ in range(49):
        tr = tm.simulate(x0, (0, 1))
        assert tr.arrangement.key == ref.arrangement.key and (tr.direct, tr.cascade, tr.failure) == (
            ref.direct,
            ref.cascade,
            ref.failure,
        )
        assert tr.arrangement.positions.tobytes() == ref.arrangement.positions.tobytes()
    # a fresh model and a 2-worker batch give the same bytes
    queries = [(x0, (0, 1)), (x0, (1, 2)), (ref.arrangement, (1, 2)), (x0, (0, 2)), (x0, (1, 0))]
    serial = [MujocoTransitionModel(sc, V).simulate(x, e) for x, e in queries]
    with MujocoTransitionModel(sc, V, RolloutOptions(workers=2)) as par:
        batch = par.simulate_batch(queries)
        assert par.stats.rollouts == sum(t.simulated for t in serial)
    for s, b in zip(serial, batch):
        assert (s.direct, s.cascade, s.failure, s.simulated) == (b.direct, b.cascade, b.failure, b.simulated)
        if s.ok:
            assert s.arrangement.key == b.arrangement.key
            assert s.arrangement.positions.tobytes() == b.arrangement.positions.tobytes()
            assert s.arrangement.quaternions.tobytes() == b.arrangement.quaternions.tobytes()
    assert serial[0].arrangement.key == ref.arrangement.key


def test_free_arm_tracks_within_the_shortcut_bound():
    sc = scene_of([make_object("far", category("mug"), 0.9, 0.4)])
    rob = default_robot()
    rng = np.random.default_rng(0)
    V = np.array(
        [Q_HOME]
        + [rob.ik(tcp_down((rng.uniform(0.3, 0.7), rng.uniform(-0.3, 0.3), rng.uniform(0.15, 0.5)))) for _ in range(4)]
    )
    tm = MujocoTransitionModel(sc, V, RolloutOptions(robot=RobotSettings(speed_factor=1.0), shortcut=False))
    for e in [(0, 1), (1, 2), (2, 3), (3, 4)]:
        assert tm.simulate(sc.arrangement(), e).ok
    assert 0 < tm.stats.max_free_deviation < tm.options.free_deviation / 2


def test_certain_direct_label_when_the_hand_passes_through_an_object():
    from casco_robot.scene import MovableObject

    tall = MovableObject(
        "tall_box", "cereal box", [Shape.box((0.05, 0.04, 0.08))], Pose.of((X_LINE, -0.03, 0.08)), mass=0.3
    )
    low = make_object("can", category("soda can"), X_LINE + 0.2, 0.0)  # far off the path
    sc = scene_of([tall, low])
    V = line_configs([-0.2, -0.12, -0.04], z=0.06)
    tm = MujocoTransitionModel(sc, V)
    assert tm.certain_direct((0, 1)) == 0  # stops 1.5 cm short of the box
    assert tm.certain_direct((1, 2)) == 0b01  # the hand's commanded path goes through the box's core
    tr = tm.simulate(sc.arrangement(), (1, 2))
    assert tr.ok and tr.direct == 0b01 and tr.cascade == 0
    # with a 3x larger allowed deviation the shrunk box is too small to be certain
    loose = MujocoTransitionModel(sc, V, RolloutOptions(blocked_deviation=0.06))
    assert loose.certain_direct((1, 2)) == 0


def test_deviation_weights_bound_every_link_point():
    """R @ |dq| bounds the exact largest link-point displacement for any configuration change,
    and is within a small factor of it (it screens the blocked check and sizes sweep samples)."""
    sc = box_and_glass()
    tm = MujocoTransitionModel(sc, line_configs([-0.2]))
    rob = default_robot()
    rng = np.random.default_rng(1)
    ratios = []
    for _ in range(200):
        q = rob.random_configuration(rng)
        dq = rng.normal(size=7) * rng.choice([0.001, 0.01, 0.1])
        exact = tm.sweep.max_point_deviation(q, q + dq)
        bound = float(tm.sweep.deviation_weights @ np.abs(dq))
        assert exact <= bound * (1 + 1e-9)
        ratios.append(bound / exact)
    assert np.median(ratios) < 4.0
    # the sweep samples respect the resolution: consecutive samples move no point more than it
    V = line_configs([-0.2, 0.1])
    cfg = tm.sweep.samples(V[0], V[1], 0.01)
    steps = [tm.sweep.max_point_deviation(a, b) for a, b in zip(cfg[:-1], cfg[1:])]
    assert max(steps) <= 0.01 and len(cfg) > 5


def test_shortcut_margin_near_misses():
    """The shortcut serves a pass at 2 cm, refuses one at 0.8 cm (inside its 1.2 cm margin), and the
    refused pass still displaces nothing in the rollout (the shortcut is conservative, not exact)."""
    V = line_configs([-0.2, 0.2])
    probe = MujocoTransitionModel(scene_of([make_object("box", category("cardboard box"), X_LINE + 0.3, 0.0)]), V)
    x_probe = probe.scene.arrangement()
    configs = probe.sweep.samples(V[0], V[1], 0.002)
    gap_far = min(gap_to(probe, q, 0, x_probe) for q in configs)  # box 30 cm off the line along x
    assert probe.shortcut_margin == pytest.approx(0.012)
    for clearance, free in [(0.02, True), (0.008, False)]:
        # move the box along x so that its closest approach to the sweep is ``clearance``
        sc = scene_of([make_object("box", category("cardboard box"), X_LINE + 0.3 - (gap_far - clearance), 0.0)])
        tm = MujocoTransitionModel(sc, V, RolloutOptions(shortcut=False))
        x0 = sc.arrangement()
        assert min(gap_to(tm, q, 0, x0) for q in configs) == pytest.approx(clearance, abs=1e-3)
        assert tm.contact_free(x0, (0, 1)) is free
        tr = tm.simulate(x0, (0, 1))
        assert tr.ok and tr.displaced == 0 and tr.arrangement.key == x0.key


def test_free_prefix_is_skipped_and_the_push_outcome_is_unchanged():
    """The physics starts where the sweep first comes within the shortcut margin of an object; the
    skipped prefix is clear of every object and the push gives the full rollout's sets."""
    sc = box_and_glass()
    V = line_configs([-0.30, -0.09])  # 15 cm of free motion before the hand reaches the box
    x0 = sc.arrangement()
    full = MujocoTransitionModel(sc, V, RolloutOptions(shortcut=False, skip_free_prefix=False))
    skip = MujocoTransitionModel(sc, V, RolloutOptions(shortcut=False))
    a, b = full.simulate(x0, (0, 1)), skip.simulate(x0, (0, 1))
    assert a.ok and b.ok and (a.direct, a.cascade) == (b.direct, b.cascade) == (0b1, 0b10)
    assert np.abs(a.arrangement.positions - b.arrangement.positions).max() < 0.005
    assert full.stats.skipped_steps == 0 and skip.stats.skipped_steps > 0.5 * len(
        skip._edge((0, 1)).ctrl
    )  # most of the approach
    # the prefix ends before the first sample within the margin, and every sample before it keeps the margin
    ed = skip._edge((0, 1))
    k = skip.sweep.first_approach(ed.configs, ed.geom_pos, x0, skip.shortcut_margin)
    assert 0 < k < len(ed.configs)
    assert skip.sweep.objects_within(ed.configs[:k], ed.geom_pos[:k], x0, skip.shortcut_margin) == 0
    assert skip.sweep.objects_within(ed.configs[k : k + 1], ed.geom_pos[k : k + 1], x0, skip.shortcut_margin) != 0
    n_skip = skip.setup.free_prefix_steps(x0, ed, skip.sweep)
    assert ed.s_end[n_skip - 1] <= (k - 1) / (len(ed.configs) - 1) < ed.s_end[n_skip]
    # an edge that starts next to an object simulates from its first step
    tr = skip.simulate(b.arrangement, (1, 0))
    assert skip.setup.free_prefix_steps(b.arrangement, skip._edge((1, 0)), skip.sweep) == 0 and tr.simulated


def test_shortcut_answer_only_when_the_shortcut_is_on_and_the_edge_is_free():
    sc = box_and_glass()
    V = line_configs([-0.30, -0.25, -0.09])  # (0, 1) passes clear of the box, (1, 2) pushes it
    x0 = sc.arrangement()
    fast = MujocoTransitionModel(sc, V)
    full = MujocoTransitionModel(sc, V, RolloutOptions(shortcut=False))
    tr = fast.shortcut_answer(x0, (0, 1))
    assert tr is not None and not tr.simulated and tr.arrangement is x0 and tr.displaced == 0
    assert fast.shortcut_answer(x0, (1, 2)) is None  # contact: only physics can answer
    assert full.shortcut_answer(x0, (0, 1)) is None  # shortcut disabled
    assert fast.stats.rollouts == 0


def heavy_box_scene(mass: float) -> Scene:
    box = make_object("box", category("cardboard box"), X_LINE, 0.0)
    box.mass = mass
    return scene_of([box])


def test_impact_transient_is_not_blocked_a_stopped_arm_is():
    V = line_configs([-0.3, 0.05])  # 35 cm at full speed into the box
    instant = RolloutOptions(blocked_duration=1e-6, blocked_peak=0.02)  # the old criterion: any 2 cm sample
    sc = heavy_box_scene(2.5)  # the hit deflects the arm beyond 2 cm for about 80 ms, then the arm pushes it
    tr = MujocoTransitionModel(sc, V).simulate(sc.arrangement(), (0, 1))
    assert tr.ok and tr.direct == 0b1, tr.detail
    assert MujocoTransitionModel(sc, V, instant).simulate(sc.arrangement(), (0, 1)).failure == "blocked"
    sc = heavy_box_scene(20.0)  # the arm cannot move it: deflected for good
    tr = MujocoTransitionModel(sc, V).simulate(sc.arrangement(), (0, 1))
    assert tr.failure == "blocked" and "deviation" in tr.detail


def test_peak_contact_force_recorded_and_force_limit_blocks():
    sc = box_and_glass()
    V = line_configs([-0.15, -0.09, -0.2])
    x0 = sc.arrangement()
    tm = MujocoTransitionModel(sc, V, RolloutOptions(shortcut=False))
    push = tm.simulate(x0, (0, 1))
    assert push.ok and 1.0 < push.peak_force < 500.0  # a box of 0.15 kg pushed at speed: tens of newtons
    free = tm.simulate(x0, (2, 0))  # ends 6 cm short of the box: no contact
    assert free.ok and free.peak_force == 0.0
    assert tm.stats.max_peak_force == push.peak_force
    limited = MujocoTransitionModel(
        sc, V, RolloutOptions(robot=RobotSettings(force_limit=0.5 * push.peak_force))
    ).simulate(x0, (0, 1))
    assert limited.failure == "blocked" and "contact force" in limited.detail and "'box'" in limited.detail
    assert limited.peak_force > 0.5 * push.peak_force
    loose = MujocoTransitionModel(
        sc, V, RolloutOptions(robot=RobotSettings(force_limit=2.0 * push.peak_force))
    ).simulate(x0, (0, 1))
    assert (loose.direct, loose.cascade, loose.failure, loose.peak_force) == (
        push.direct,
        push.cascade,
        None,
        push.peak_force,
    )
    with MujocoTransitionModel(sc, V, RolloutOptions(workers=2, shortcut=False)) as par:
        batch = par.simulate_batch([(x0, (0, 1)), (x0, (2, 0)), (x0, (2, 1))])
        assert par.stats.max_peak_force == max(t.peak_force for t in batch)
    assert batch[0].peak_force == push.peak_force and batch[1].peak_force == 0.0 and batch[2].peak_force > 1.0
    with pytest.raises(ConfigError, match="force_limit must be a force > 0 N"):
        RolloutOptions(robot=RobotSettings(force_limit=0.0)).validate()


def test_cap_is_a_safety_net_that_names_the_moving_objects():
    sc = box_and_glass()
    V = line_configs([-0.15, -0.09])
    x0 = sc.arrangement()
    tr = MujocoTransitionModel(
        sc, V, RolloutOptions(robot=RobotSettings(settle_cap=0.005, settle_window=0.001))
    ).simulate(x0, (0, 1))
    assert tr.failure == "unsettled" and "glass" in tr.detail and "mm/s" in tr.detail, tr.detail
    assert RolloutOptions().robot.settle_cap >= 20.0
    with pytest.raises(RolloutError, match="blocked_peak"):
        RolloutOptions(blocked_peak=0.01).validate()
    with pytest.raises(RolloutError, match="settle_timestep"):
        RolloutOptions(settle_timestep=-1.0).validate()


def test_objects_that_stay_within_the_snap_thresholds_are_at_rest_whatever_their_speed():
    sc = box_and_glass()
    V = line_configs([-0.15, -0.09])
    x0 = sc.arrangement()
    ref_model = MujocoTransitionModel(sc, V)
    ref = ref_model.simulate(x0, (0, 1))
    # speeds no contact solver ever gets below: only the stillness criterion can end the settle phase
    still = MujocoTransitionModel(
        sc, V, RolloutOptions(robot=RobotSettings(settle_linear_speed=1e-12, settle_angular_speed=1e-12))
    )
    tr = still.simulate(x0, (0, 1))
    assert tr.ok and (tr.direct, tr.cascade) == (ref.direct, ref.cascade), tr.detail
    assert still.stats.settle_time < 3.0  # far from the 20 s cap
    pos_dev, _ = tr.arrangement.deviation(ref.arrangement)
    assert pos_dev.max() < 1e-3
    never = MujocoTransitionModel(
        sc,
        V,
        RolloutOptions(
            robot=RobotSettings(settle_linear_speed=1e-12, settle_angular_speed=1e-12, settle_still_window=30.0)
        ),
    )
    assert never.simulate(x0, (0, 1)).failure == "unsettled"


def test_toppled_bottle_rolls_to_rest_before_the_cap():
    """A tall bottle knocked over by the hand lies still within seconds: the rollout is not 'unsettled'."""
    bottle = make_object("bottle", category("glass bottle"), X_LINE, 0.0)
    sc = scene_of([bottle])
    V = line_configs([-0.15, 0.08], z=0.15)  # the hand sweeps through the bottle at 15 cm height
    tm = MujocoTransitionModel(sc, V)
    tr = tm.simulate(sc.arrangement(), (0, 1))
    assert tr.ok and tr.direct == 0b1, tr.detail
    _, rot = tr.arrangement.deviation(sc.arrangement())
    assert rot[0] > np.radians(60)  # it toppled
    assert tm.stats.settle_time < 5.0


def test_speculation_gives_the_one_at_a_time_results_and_pauses_on_busy_cores(monkeypatch):
    """Speculative rollouts in a thread: a later request takes the same transition a fresh model computes;
    ending the speculation stops what runs and drops what waits; and while the threads get too little of
    a core (other work on the machine), speculation submits nothing but a probe every 16th request."""
    import planning.speculation as sp

    monkeypatch.setattr(sp, "_CORE_SHARE", [1.0])  # as on free cores (a busy machine may have lowered it)
    sc = box_and_glass()
    V = line_configs([-0.15, -0.09, -0.05])
    x0 = sc.arrangement()
    queries = [(x0, (0, 1)), (x0, (1, 2)), (x0, (0, 2)), (x0, (2, 0))]
    serial = [MujocoTransitionModel(sc, V, RolloutOptions(workers=1)).simulate(x, e) for x, e in queries]
    with MujocoTransitionModel(sc, V, RolloutOptions(workers=2)) as tm:
        tm.speculate(queries, depth=len(queries))
        got = [tm.simulate(x, e) for x, e in queries]
        st = tm.stats
        assert 0 < st.speculative_used <= st.speculative and st.rollouts == sum(t.simulated for t in serial)
        for a, b in zip(got, serial):
            assert (a.direct, a.cascade, a.failure, a.peak_force) == (b.direct, b.cascade, b.failure, b.peak_force)
            if b.ok:
                assert a.arrangement.positions.tobytes() == b.arrangement.positions.tobytes()
        assert got[0].ok
        later = [(got[0].arrangement, (1, 2)), (got[0].arrangement, (1, 0))]
        tm.speculate(later, depth=len(later))
        tm.end_speculation()
        assert tm._threads.pool.speculative_in_flight() <= 1  # at most the running one, stopped at its next chunk
        assert (
            tm.simulate(*later[0]).arrangement.key == MujocoTransitionModel(sc, V).simulate(*later[0]).arrangement.key
        )
    sp._CORE_SHARE[0] = 0.1
    with MujocoTransitionModel(sc, V, RolloutOptions(workers=2)) as tm:
        for _ in range(sp.SPECULATION_PROBE_EVERY - 1):
            tm.speculate(queries[:1])
            assert tm._threads.pool.speculative_in_flight() == 0
        tm.speculate(queries[:1])  # the probe
        assert tm._threads.pool.holds((x0.key, (0, 1)))
