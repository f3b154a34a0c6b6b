"""The case-study presets reproduce the paper's qualitative results (section 10).

The workcell (planner/presets/workcell.json) was calibrated so that, at the
shipped N = 1000 and seed 0, and as well for seeds 1 and 2 (checked when it
was made): every optimum attempts five of the six goals (paper Fig. 6);
success is highest for G1 (loose), lowest for G2 (tight); on G3 (mixed)
relaxing each deadline by 5 minutes lowers the optimum by 0 to about 25 %
with at least one goal at 0 % (Table II)."""

from __future__ import annotations

import numpy as np
import pytest

from planner.plan import Instance
from planner.presets import load_preset, preset_names
from planner.scenario import replace_goal
from planner.search import Status, solve


@pytest.fixture(scope="module")
def solved():
    out = {}
    for name in ("case-loose", "case-tight", "case-mixed"):
        inst = Instance.build(load_preset(name))
        out[name] = (inst, solve(inst))
    return out


def test_presets_ship_the_three_assignments():
    assert preset_names() == ["case-loose", "case-tight", "case-mixed"]
    for name in preset_names():
        s = load_preset(name)
        assert len(s.goals) == 6 and len(s.locations) == 8
        assert s.floor.width_m == 100 and s.floor.height_m == 100
        assert s.robot.v_max == 1.3 and s.robot.capacity == 2
        assert max(g.t_max for g in s.goals) <= 30 * 60
        assert s.simulation.samples == 1000


@pytest.mark.parametrize("name", ["case-loose", "case-tight", "case-mixed"])
def test_optimum_attempts_five_of_six(solved, name):
    _, r = solved[name]
    assert r.status == Status.OPTIMAL
    assert len(r.best.attempted) == 5 and len(r.best.skipped) == 1


def mean_success(r):
    return float(np.mean(list(r.best.success.values())))


def test_success_highest_for_loose_lowest_for_tight(solved):
    loose, tight, mixed = (mean_success(solved[n][1]) for n in ("case-loose", "case-tight", "case-mixed"))
    assert loose > mixed > tight


def test_windows_are_loose_tight_and_mixed():
    width = {n: [g.t_max - g.t_min for g in load_preset(n).goals] for n in preset_names()}
    assert min(width["case-loose"]) > max(width["case-tight"])
    assert set(width["case-mixed"]) <= set(width["case-loose"]) | set(width["case-tight"])
    assert set(width["case-mixed"]) & set(width["case-loose"])
    assert set(width["case-mixed"]) & set(width["case-tight"])


def test_mixed_sensitivity_is_in_the_papers_range(solved):
    inst, r = solved["case-mixed"]
    s = inst.scenario
    red = []
    for g in s.goals:
        rr = solve(inst.with_scenario(replace_goal(s, g.id, t_max=g.t_max + 300)))
        red.append((r.best.cost - rr.best.cost) / r.best.cost * 100)
    assert min(red) >= 0.0
    assert max(red) <= 25.0
    assert sum(1 for x in red if x == pytest.approx(0.0, abs=1e-9)) >= 1
    assert sum(1 for x in red if x > 1.0) >= 3  # the table tells the goals apart
