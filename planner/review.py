"""Near-optimal band, diversity (paper eqs. 3 to 5), diverse selection, and
the difference between two plans (model section 7)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

from .plan import Evaluation, Instance, PlanDiff, compare, task_plan
from .scenario import Diversity, Scenario
from .search import Callbacks, SolveResult, StoppingCriterion, solve
from .search.stop import Clock
from .sensitivity import (
    counterfactuals_from,
    relax_tasks,
    require_tasks,
    run_tasks,
    sensitivity_from,
)

__all__ = ["Review", "d1", "d2", "diverse_plans", "diversity", "pairwise", "review",
           "select_diverse"]


def d1(a: Sequence[str], b: Sequence[str]) -> int:
    """Eq. 3: sum over goals attempted in both of |pos in a - pos in b|."""
    pb = {g: k for k, g in enumerate(b)}
    return sum(abs(k - pb[g]) for k, g in enumerate(a) if g in pb)


def d2(skipped_a: Sequence[str], skipped_b: Sequence[str]) -> int:
    """Eq. 4: goals skipped in one plan but not the other."""
    return len(set(skipped_a) ^ set(skipped_b))


def diversity(a: Evaluation, b: Evaluation, w1: float = 1.0, w2: float = 1.0) -> float:
    """Eq. 5: D = w1 * D1 + w2 * D2."""
    return w1 * d1(a.attempted, b.attempted) + w2 * d2(a.skipped, b.skipped)


def select_diverse(band: Sequence[Evaluation], div: Diversity,
                   first: Optional[Evaluation] = None) -> list[Evaluation]:
    """Greedy selection: the optimum first (``first``, the search's plan, when
    given: with tied optima it decides which one); each round every candidate
    scores its least D to the plans chosen, the highest score is added (lower
    cost, then the attempted order, breaking ties); stop at ``count`` plans or
    when the best score is below ``min_diversity``."""
    if not band and first is None:
        return []
    pool = sorted(band, key=lambda p: (p.cost, tuple(p.attempted)))
    if first is None:
        first = pool[0]
    chosen = [first]
    rest = [p for p in pool if p.key() != first.key()]
    score = {id(p): diversity(p, chosen[0], div.order_weight, div.skip_weight) for p in rest}
    while len(chosen) < div.count and rest:
        # rest is in (cost, attempted) order: the first of the highest scores
        # is the cheapest of them
        best = rest[0]
        for p in rest[1:]:
            if score[id(p)] > score[id(best)]:
                best = p
        if score[id(best)] < div.min_diversity:
            break
        chosen.append(best)
        rest = [p for p in rest if p is not best]
        for p in rest:
            score[id(p)] = min(score[id(p)], diversity(p, best, div.order_weight, div.skip_weight))
    # shown in cost order, the optimum first
    return [first] + sorted(chosen[1:], key=lambda p: (p.cost, tuple(p.attempted)))


def pairwise(plans: Sequence[Evaluation], div: Diversity) -> list[list[float]]:
    return [[diversity(a, b, div.order_weight, div.skip_weight) for b in plans] for a in plans]


# ---------------------------------------------------------------------------
# The full review a person decides on


@dataclass
class Review:
    """Everything the robot presents for one revision of the constraints."""

    result: SolveResult  # the optimum (with the band)
    diverse: list[Evaluation]  # the optimum first
    diversity_matrix: list[list[float]]
    diffs: list[PlanDiff]  # diverse[k] against the optimum
    sensitivity: Optional[Any] = None  # SensitivityReport
    skipped: list[Any] = field(default_factory=list)  # Counterfactual per skipped goal
    elapsed_s: float = 0.0
    task_plans: list[list[dict[str, Any]]] = field(default_factory=list)  # per diverse plan

    @property
    def best(self) -> Optional[Evaluation]:
        return self.result.best

    def to_dict(self) -> dict[str, Any]:
        r = self.result
        return {
            "status": r.status.value,
            "best": r.best.to_dict() if r.best else None,
            "diverse": [p.to_dict() for p in self.diverse],
            "diversity": self.diversity_matrix,
            "diffs": [d.to_dict() for d in self.diffs],
            "band_size": len(r.band),
            "stats": r.stats(),
            "infeasibility": r.infeasibility.to_dict() if r.infeasibility else None,
            "sensitivity": self.sensitivity.to_dict() if self.sensitivity is not None else None,
            "skipped": [c.to_dict() for c in self.skipped],
            "task_plans": self.task_plans,
            "elapsed_s": self.elapsed_s,
        }


def diverse_plans(result: SolveResult, div: Diversity) -> list[Evaluation]:
    """The diverse plans of a solve's band, the search's optimum first."""
    if result.best is None:
        return []
    return select_diverse(result.band, div, first=result.best)


def review(problem: Instance | Scenario, *, workers: Optional[int] = None,
           time_limit: Optional[float] = None, callbacks: Optional[Callbacks] = None,
           stop: Optional[StoppingCriterion] = None,
           with_sensitivity: bool = True, with_skipped: bool = True,
           max_open_bytes: Optional[int] = None) -> Review:
    """Optimum and band, diverse plans, the deadline sensitivity table and why
    each skipped goal was skipped; the re-solves run in ``workers`` processes,
    each seeded with the plans known to be feasible in it.  Progress goes to
    ``callbacks`` with its phase (search, band, explain, sensitivity,
    counterfactuals).
    When ``stop`` fires (a cancel), every solve returns its best plan so far
    and the review is made of what was found, with each part's status."""
    clock = Clock()
    inst = problem if isinstance(problem, Instance) else Instance.build(problem)
    div = inst.scenario.diversity
    mem = {} if max_open_bytes is None else {"max_open_bytes": max_open_bytes}
    result = solve(inst, time_limit=time_limit, stop=stop, collect_band=True, callbacks=callbacks,
                   workers=workers, **mem)
    diverse = diverse_plans(result, div)
    rt = relax_tasks(inst, result) if with_sensitivity and result.best is not None else []
    qt = require_tasks(inst, result) if with_skipped else []
    solved = run_tasks(inst, rt + qt, workers=workers, time_limit=time_limit, stop=stop,
                       callbacks=callbacks, clock=clock, base=result)
    sens = sensitivity_from(inst, result, rt, solved[:len(rt)]) if rt else None
    skipped = counterfactuals_from(result, qt, solved[len(rt):])
    best = diverse[0] if diverse else None
    return Review(
        result=result, diverse=diverse, diversity_matrix=pairwise(diverse, div),
        diffs=[compare(best, p, inst.goal_ids) for p in diverse] if best else [],
        sensitivity=sens, skipped=skipped, elapsed_s=clock.elapsed(),
        task_plans=[task_plan(inst, p.actions) for p in diverse])
