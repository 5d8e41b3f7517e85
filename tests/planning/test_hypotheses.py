"""Risk-bounded CaSCo over physics hypotheses (planning/hypotheses.py): the ensemble model's search is exact
against brute force on synthetic ensembles, its plans bound every member, and a small MuJoCo case."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from casco_robot.errors import ConfigError
from casco_robot.objectsets import RiskTable
from planning.hypotheses import EnsembleModel, HypothesisOptions, JointArrangement
from planning.search import SearchOptions, casco_search
from planning.synthetic import exhaustive_search, hypothesis_variant, make_instance, simple_path_reference

VARIANTS = ("zero", "mcr", "certain", "max", "combined")
RULES = (("any", 0.0), ("share", 0.34))


def ensemble_of(seed: int, members: int, rule: str, share: float):
    """Instance ``seed`` (small: the joint state space is the members' product) with its model replaced by an
    ensemble of itself and ``members - 1`` variants."""
    inst = make_instance(seed, vertices=(6, 9), objects=(2, 4))
    ms = [inst.model] + [hypothesis_variant(inst.model, 1000 * seed + k) for k in range(1, members)]
    model = EnsembleModel(ms, HypothesisOptions(members=members, failure_rule=rule, failure_share=share))
    return inst, model, dict(inst.problem(), model=model)


@functools.cache
def suite(rule: str, share: float):
    """Seeded ensembles of three members whose joint state space the brute force exhausts quickly."""
    out = []
    for seed in range(60):
        inst, model, problem = ensemble_of(seed, 3, rule, share)
        try:
            out.append((inst, model, problem, exhaustive_search(**problem, max_states=4000).optimum))
        except RuntimeError:  # too large a joint state space for a unit test
            continue
    assert len(out) >= 35
    return out


@pytest.mark.parametrize("rule,share", RULES)
@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_returns_the_ensembles_brute_force_optimum(rule, share, variant):
    for inst, _model, problem, optimum in suite(rule, share):
        res = casco_search(**problem, options=SearchOptions(heuristic=variant))
        assert res.cost == optimum, (inst.seed, rule, variant, res.cost, optimum)
        assert res.status == ("no path" if optimum == np.inf else "optimal")


@pytest.mark.parametrize("rule,share", RULES)
def test_simple_paths_match_the_enumerated_ensemble_optimum(rule, share):
    for inst, _model, problem, _ in suite(rule, share)[::2]:
        risk, _length = simple_path_reference(**problem)
        for variant in ("zero", "certain"):
            res = casco_search(**problem, options=SearchOptions(heuristic=variant, simple_paths=True))
            assert res.cost == risk, (inst.seed, rule, variant)


def test_the_suite_is_varied_and_the_ensemble_costs_at_least_the_nominal():
    differs = 0
    for inst, _model, _problem, optimum in suite("any", 0.0):
        nominal = exhaustive_search(**inst.problem()).optimum
        assert optimum >= nominal  # "any": every member's route must exist and its union is paid
        differs += optimum != nominal
    assert differs >= 3


@pytest.mark.parametrize("rule,share", RULES)
def test_a_plan_bounds_every_member_it_holds_in(rule, share):
    # Replaying the plan in each member alone: under "any" every member completes it and displaces no
    # object the plan did not pay for; under "share" at most share * M members fail it, and the survivors
    # are bounded the same way.
    checked = 0
    for inst, model, problem, _ in suite(rule, share):
        res = casco_search(**problem, options=SearchOptions())
        if not res.found:
            continue
        charged = 0
        for a, b in zip(res.direct, res.cascade):
            charged |= a | b
        risk = RiskTable(inst.risks.tolist())
        assert risk(charged) == res.cost
        failed = 0
        for member in model.members:
            x, own, ok = inst.x0, 0, True
            for e in zip(res.path, res.path[1:]):
                tr = member.simulate(x, e)
                if not tr.ok:
                    ok = False
                    break
                own |= tr.direct | tr.cascade
                x = tr.arrangement
            failed += not ok
            if ok:
                assert own & ~charged == 0, (inst.seed, own, charged)
        assert failed <= share * len(model.members)
        checked += 1
    assert checked >= 20


def test_one_member_is_the_members_own_model():
    for seed in range(40):
        inst = make_instance(seed)
        one = EnsembleModel([inst.model], HypothesisOptions())
        a = casco_search(**inst.problem(), options=SearchOptions())
        b = casco_search(**dict(inst.problem(), model=one), options=SearchOptions())
        assert (a.cost, a.path) == (b.cost, b.path)


def test_joint_arrangement_key_and_dead_members():
    inst = make_instance(3)
    x, y = inst.model.encode([0] * inst.model.num_objects), inst.model.encode([1] * inst.model.num_objects)
    j1, j2 = JointArrangement([x, y]), JointArrangement([x, y])
    assert j1 == j2 and hash(j1) == hash(j2) and j1 != JointArrangement([y, x]) and j1 != x
    dead = JointArrangement([None, y])
    assert np.array_equal(dead.positions, y.positions) and dead != JointArrangement([y, None])
    assert len(dead) == inst.model.num_objects


def test_options_are_checked():
    for bad in (dict(members=0), dict(failure_rule="most"), dict(failure_share=1.0), dict(seed=-1)):
        with pytest.raises(ConfigError):
            HypothesisOptions(**bad).validate()


# ----------------------------------------------------------------------------- MuJoCo


def test_mujoco_ensemble_plans_the_cascade_example_and_runs_members_side_by_side():
    from planning.planner import Planner, PlannerOptions, planner_search_options
    from planning.rollout import RolloutOptions
    from tests.planning.test_search_mujoco import ROUTE_B, cascade_scene

    scene, roadmap, risks = cascade_scene()
    results = {}
    for workers in (1, 2):
        opts = PlannerOptions(
            graph="roadmap",
            cache_dir=None,
            rollout=RolloutOptions(workers=workers),
            hypotheses=HypothesisOptions(members=3, seed=1),
        )
        with Planner(scene, risks, opts, roadmap=roadmap) as pl:
            model = pl.model
            assert isinstance(model, EnsembleModel) and len(model.members) == 3
            res = pl.plan(planner_search_options()).search
            assert res.status == "optimal" and res.path == ROUTE_B
            x0 = scene.arrangement()
            j = model.joint(x0)
            assert j.members[0] is model.members[0].start_arrangement and j.members[0].key == x0.key
            assert all(j.members[k].key != x0.key for k in (1, 2))  # the members' poses are nudged
            # every member predicts its own evolution; the plan pays the union
            final = res.arrangements[-1]
            assert isinstance(final, JointArrangement) and len(final.members) == 3
            results[workers] = (res.path, res.risk, [a.key for a in res.arrangements], model.stats.rollouts)
    assert results[1] == results[2]  # side by side: bit-identical
