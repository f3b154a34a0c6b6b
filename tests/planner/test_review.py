"""Diversity (eqs. 3 to 5), the greedy diverse selection, and plan comparison."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from planner.plan import Evaluation, Instance
from planner.presets import preset_document
from planner.plan import compare
from planner.review import d1, d2, diversity, pairwise, review, select_diverse
from planner.samples import build_world
from planner.scenario import Diversity, parse_scenario
from planner.search import solve

from .enumerator import enumerate_plans, run_plan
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


def ref_d1(a, b):
    """Eq. 3, written out: for each goal attempted in both orders, the
    distance between its two positions."""
    return sum(abs(a.index(g) - b.index(g)) for g in a if g in b)


def ref_d2(skipped_a, skipped_b):
    """Eq. 4, written out: goals skipped in exactly one of the two plans."""
    return sum(1 for g in skipped_a if g not in skipped_b) + sum(
        1 for g in skipped_b if g not in skipped_a)


def test_reference_diversity_by_hand():
    assert ref_d1(["g1", "g2", "g3"], ["g3", "g2", "g1"]) == 4
    assert ref_d1(["g1", "g2"], ["g2", "g4"]) == 1
    assert ref_d2(["g1", "g4"], ["g2"]) == 3 and ref_d2([], []) == 0


def reference_selection(band, count, w1, w2, min_div, first=None):
    """The rule of section 7, written out plainly with its own D1 and D2;
    ``first`` is the optimum to start from (default: the cheapest)."""
    cands = list(band)
    if first is None:
        first = min(cands, key=lambda p: (p.cost, p.attempted))
    chosen = [first]
    cands = [p for p in cands if p.attempted != first.attempted]
    while len(chosen) < count and cands:
        scored = []
        for p in cands:
            s = min(w1 * ref_d1(p.attempted, c.attempted) + w2 * ref_d2(p.skipped, c.skipped)
                    for c in chosen)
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


def attempted_sets(plans):
    """The plans chosen, the first one first (the order of the others is not
    the selection's business)."""
    return [tuple(plans[0].attempted)] + sorted(tuple(p.attempted) for p in plans[1:])


@pytest.mark.parametrize("seed", range(30))
def test_selection_matches_an_independent_implementation(seed):
    """select_diverse against reference_selection, which computes D1 and D2
    itself (ref_d1, ref_d2), on random bands with ties in cost."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 6))  # 3 goals have 16 distinct attempted orders
    band = random_band(rng, n, int(rng.integers(1, 16)))
    div = Diversity(count=int(rng.integers(1, 6)), order_weight=float(rng.choice([0.5, 1, 2])),
                    skip_weight=float(rng.choice([0, 1, 3])), min_diversity=float(rng.choice([0, 1, 3])))
    got = select_diverse(band, div)
    ref = reference_selection(band, div.count, div.order_weight, div.skip_weight, div.min_diversity)
    assert attempted_sets(got) == attempted_sets(ref)


def test_selection_on_real_bands():
    for k in (4, 5, 16, 26):
        sc = small_instance(k)
        r = solve(sc, collect_band=True, explain=False)
        div = sc.diversity
        got = select_diverse(r.band, div)
        ref = reference_selection(r.band, div.count, div.order_weight, div.skip_weight, div.min_diversity)
        assert attempted_sets(got) == attempted_sets(ref)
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
    """The review of case-mixed (200 samples) against the exhaustive
    enumerator on a bank built apart: the optimum's cost; the band is every
    attempted order whose cheapest feasible plan is within (1 + band) of the
    optimum, at that plan's cost; the diverse plans are reference_selection
    (its own D1, D2) over the band from the search's optimum (an exact tie of
    two optima is the search's to break), each costing what the test
    simulator runs it to; each diff is the simulator's difference from the
    optimum; the skipped goals are those the enumerated optimum skips, and
    each one's counterfactual costs the enumerated optimum with it required."""
    doc = {**preset_document("case-mixed"), "simulation": {"samples": 200}}
    s = parse_scenario(doc)
    world = build_world(s)
    ref = enumerate_plans(s, world)
    rv = review(Instance.build(s), workers=1)
    div = s.diversity
    assert rv.result.best.cost == pytest.approx(ref.cost, rel=1e-9)
    limit = (1 + div.band) * ref.cost
    band = {order: c for order, c in ref.plans.items() if c <= limit * (1 + 1e-12)}
    assert len(band) <= div.band_limit
    assert {tuple(p.attempted): p.cost for p in rv.result.band} == pytest.approx(band, rel=1e-9)
    chosen = reference_selection(rv.result.band, div.count, div.order_weight, div.skip_weight,
                                 div.min_diversity, first=rv.result.best)
    assert attempted_sets(rv.diverse) == attempted_sets(chosen)
    assert rv.diverse[0].attempted == rv.result.best.attempted
    assert 1 < len(rv.diverse) <= div.count
    runs = [run_plan(s, world, p.actions) for p in rv.diverse]
    for p, r in zip(rv.diverse, runs):
        assert r.feasible and r.attempted == p.attempted
        assert p.cost == pytest.approx(r.cost, rel=1e-12)
        assert p.cost == pytest.approx(band[tuple(p.attempted)], rel=1e-9)
        assert p.success == pytest.approx(r.success)
    for d, r in zip(rv.diffs, runs):
        assert d.cost_change == pytest.approx(r.cost - runs[0].cost, abs=1e-9)
        assert d.robot_takes == [g for g in r.attempted if g not in runs[0].attempted]
        assert d.person_takes == [g for g in runs[0].attempted if g not in r.attempted]
    assert rv.diffs[0].same and not any(d.same for d in rv.diffs[1:])
    assert [r.goal for r in rv.sensitivity.rows] == [g["id"] for g in doc["goals"]]
    skipped = run_plan(s, world, ref.actions).skipped
    assert [c.goal for c in rv.skipped] == skipped and skipped
    for c in rv.skipped:
        forced = parse_scenario({**doc, "constraints": {"must_attempt": [c.goal]}})
        assert c.cost == pytest.approx(enumerate_plans(forced, world).cost, rel=1e-9)


def test_the_searchs_optimum_comes_first_on_a_tie():
    G = ["g1", "g2"]
    best = plan(["g2", "g1"], G, 10.0)
    tied = plan(["g1", "g2"], G, 10.0)
    other = plan(["g1"], G, 11.0)
    got = select_diverse([tied, other, best], Diversity(count=3), first=best)
    assert got[0] is best and tied in got
    assert select_diverse([tied, other, best], Diversity(count=3))[0] is tied
