"""Diversity (eqs. 3 to 5), the greedy diverse selection, and plan comparison."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from planner.plan import Evaluation, Instance
from planner.presets import load_preset
from planner.review import compare, d1, d2, diversity, pairwise, review, select_diverse
from planner.scenario import Diversity
from planner.search import solve

from .test_enumerate import small_instance


def plan(attempted, all_goals, cost, success=None):
    skipped = [g for g in all_goals if g not in attempted]
    succ = {g: (success or {}).get(g, 1.0 if g in attempted else 0.0) for g in all_goals}
    return Evaluation(actions=[], attempted=list(attempted), skipped=skipped, cost=cost,
                      human_cost=cost, robot_cost=0.0, success=succ, feasible=True, violations=[])


def test_d1_sums_position_differences_of_common_goals():
    assert d1(["g1", "g2", "g3"], ["g3", "g2", "g1"]) == 2 + 0 + 2
    assert d1(["g1", "g2"], ["g2", "g4"]) == 1  # only g2 is in both: position 1 vs 0
    assert d1([], ["g1"]) == 0


def test_d2_counts_goals_skipped_in_one_plan_only():
    assert d2(["g1"], ["g1"]) == 0
    assert d2(["g1", "g4"], ["g2"]) == 3
    G = ["g1", "g2", "g3", "g4"]
    a, b = plan(["g2", "g3"], G, 1.0), plan(["g3", "g1", "g2"], G, 2.0)
    # D1: g2 0 vs 2, g3 1 vs 0 -> 3; D2: g1 skipped in a only, g4 in both -> 1
    assert diversity(a, b, 1.0, 1.0) == 4
    assert diversity(a, b, 2.0, 0.5) == 6.5
    assert diversity(a, b) == diversity(b, a)


def reference_selection(band, count, w1, w2, min_div):
    """The rule of section 7, written out plainly."""
    cands = list(band)
    first = min(cands, key=lambda p: (p.cost, p.attempted))
    chosen = [first]
    cands.remove(first)
    while len(chosen) < count and cands:
        scored = []
        for p in cands:
            s = min(w1 * d1(p.attempted, c.attempted) + w2 * d2(p.skipped, c.skipped) for c in chosen)
            scored.append((-s, p.cost, p.attempted, p))
        scored.sort(key=lambda t: t[:3])
        s, _, _, p = scored[0]
        if -s < min_div:
            break
        chosen.append(p)
        cands.remove(p)
    return chosen


def random_band(rng, n_goals, n_plans):
    G = [f"g{k}" for k in range(1, n_goals + 1)]
    seen, band = set(), []
    while len(band) < n_plans:
        k = int(rng.integers(0, n_goals + 1))
        att = tuple(rng.permutation(G)[:k])
        if att in seen:
            continue
        seen.add(att)
        band.append(plan(att, G, float(np.round(rng.uniform(10, 20), 1))))  # ties happen
    return band


@pytest.mark.parametrize("seed", range(30))
def test_selection_matches_an_independent_implementation(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 6))  # 3 goals have 16 distinct attempted orders
    band = random_band(rng, n, int(rng.integers(1, 16)))
    div = Diversity(count=int(rng.integers(1, 6)), order_weight=float(rng.choice([0.5, 1, 2])),
                    skip_weight=float(rng.choice([0, 1, 3])), min_diversity=float(rng.choice([0, 1, 3])))
    got = select_diverse(band, div)
    ref = reference_selection(band, div.count, div.order_weight, div.skip_weight, div.min_diversity)
    assert [p.attempted for p in got] == [p.attempted for p in ref]


def test_selection_on_real_bands():
    for k in (4, 5, 16, 26):
        sc = small_instance(k)
        r = solve(sc, collect_band=True, explain=False)
        div = sc.diversity
        got = select_diverse(r.band, div)
        ref = reference_selection(r.band, div.count, div.order_weight, div.skip_weight, div.min_diversity)
        assert [p.attempted for p in got] == [p.attempted for p in ref]
        assert got[0].cost == r.best.cost


def test_chosen_plans_are_at_least_min_diversity_apart():
    rng = np.random.default_rng(7)
    band = random_band(rng, 5, 30)
    div = Diversity(count=5, min_diversity=3)
    got = select_diverse(band, div)
    for a, b in itertools.combinations(got, 2):
        assert diversity(a, b) >= 3
    m = pairwise(got, div)
    assert all(m[i][i] == 0 for i in range(len(got)))


def test_compare_names_every_change():
    G = ["g1", "g2", "g3", "g4"]
    a = plan(["g1", "g2", "g3"], G, 10.0, {"g1": 0.9, "g2": 0.8, "g3": 0.7})
    b = plan(["g2", "g1", "g4"], G, 12.5, {"g1": 0.9, "g2": 0.6, "g4": 0.5})
    d = compare(a, b, G)
    assert d.cost_change == pytest.approx(2.5)
    assert d.robot_takes == ["g4"] and d.person_takes == ["g3"]
    assert d.order_moves == [{"goal": "g1", "from": 1, "to": 2}, {"goal": "g2", "from": 2, "to": 1}]
    changed = {c["goal"]: (c["before"], c["after"]) for c in d.success_changes}
    assert changed == {"g2": (0.8, 0.6), "g3": (0.7, 0.0), "g4": (0.0, 0.5)}
    assert not d.same and compare(a, a, G).same


def test_review_of_the_mixed_case_study():
    inst = Instance.build(load_preset("case-mixed"))
    rv = review(inst, workers=1)
    div = inst.scenario.diversity
    assert rv.diverse[0].cost == rv.result.best.cost
    assert 1 < len(rv.diverse) <= div.count
    assert all(p.cost <= (1 + div.band) * rv.result.best.cost + 1e-9 for p in rv.diverse)
    assert rv.diffs[0].same
    assert len(rv.sensitivity.rows) == 6
    assert [c.goal for c in rv.skipped] == rv.result.best.skipped


def test_the_searchs_optimum_comes_first_on_a_tie():
    G = ["g1", "g2"]
    best = plan(["g2", "g1"], G, 10.0)
    tied = plan(["g1", "g2"], G, 10.0)
    other = plan(["g1"], G, 11.0)
    got = select_diverse([tied, other, best], Diversity(count=3), first=best)
    assert got[0] is best and tied in got
    assert select_diverse([tied, other, best], Diversity(count=3))[0] is tied
