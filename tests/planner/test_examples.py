"""The paper's two refinement examples (VII-C) on the mixed assignment G3."""

from __future__ import annotations

import pytest

from planner.plan import Instance, evaluate
from planner.presets import load_preset
from planner.refine import History, allow_skip, relax_deadline, require, set_min_success
from planner.review import review
from planner.search import Status, solve


@pytest.fixture(scope="module")
def g3():
    inst = Instance.build(load_preset("case-mixed"))
    return inst, review(inst, workers=2)


def test_example_1_person_takes_two_goals_and_forces_a_third(g3):
    inst, rv = g3
    best = rv.result.best
    # the person takes over the two goals the robot is most likely to miss and
    # makes it do the one it skipped, with at least 0.9 success
    take = sorted(best.attempted, key=lambda g: (best.success[g], g))[:2]
    force = best.skipped[0]
    h = History.start(inst.scenario)
    rev = h.add([require(force), allow_skip(take[0]), allow_skip(take[1]), set_min_success(force, 0.9)])
    r = solve(inst.with_scenario(rev.scenario))
    assert r.status == Status.OPTIMAL
    p = r.best
    assert force in p.attempted and p.success[force] >= 0.9
    assert take[0] in p.skipped and take[1] in p.skipped
    assert evaluate(inst.with_scenario(rev.scenario), p.actions).feasible


def test_example_2_relaxing_the_top_two_deadlines_lowers_the_cost(g3):
    inst, rv = g3
    top = [row.goal for row in rv.sensitivity.ranked()[:2]]
    assert all(row.reduction_pct > 0 for row in rv.sensitivity.ranked()[:2])
    s = inst.scenario
    h = History.start(s)
    rev = h.add([relax_deadline(g, s.goal(g).t_max + s.sensitivity.relax_s) for g in top])
    relaxed = inst.with_scenario(rev.scenario)
    r = solve(relaxed)
    assert r.best.cost < rv.result.best.cost
    # the plan first presented costs no more under the relaxed deadlines
    # (common random numbers: only the deadlines differ) and strictly less
    # when it attempts a relaxed goal it could miss
    again = evaluate(relaxed, rv.diverse[0].actions)
    assert again.cost <= rv.diverse[0].cost + 1e-9
    if any(g in rv.diverse[0].attempted and rv.diverse[0].success[g] < 1 for g in top):
        assert again.cost < rv.diverse[0].cost
