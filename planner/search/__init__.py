"""Exact anytime search for the least-cost feasible plan on the samples."""

from __future__ import annotations

from typing import Optional

from ..plan import EPS, Instance, evaluate
from ..scenario import Scenario
from .bnb import BranchAndBound, greedy_plan
from .stop import (
    AnyOf,
    Callbacks,
    Cancelled,
    FunctionCallbacks,
    Infeasibility,
    MaxNodes,
    MaxRuntime,
    Progress,
    SolveResult,
    Status,
    StoppingCriterion,
)

__all__ = [
    "AnyOf", "Callbacks", "Cancelled", "FunctionCallbacks", "Infeasibility", "MaxNodes",
    "MaxRuntime", "Progress", "SolveResult", "Status", "StoppingCriterion", "solve",
    "explain_infeasibility",
]


def solve(problem: Instance | Scenario, *, time_limit: Optional[float] = None,
          node_limit: Optional[int] = None, stop: Optional[StoppingCriterion] = None,
          callbacks: Optional[Callbacks] = None, collect_band: bool = False,
          explain: bool = True) -> SolveResult:
    """The exact optimum of the sampled problem (or the best plan found when a
    limit stops the search, with its proven lower bound and gap).

    With ``collect_band`` every feasible plan within the scenario's
    ``diversity.band`` of the optimum is kept (one per attempted order, the
    cheapest action plan each, up to ``band_limit``) in ``result.band``."""
    inst = problem if isinstance(problem, Instance) else Instance.build(problem)
    crit = [c for c in (stop,
                        MaxRuntime(time_limit) if time_limit is not None else None,
                        MaxNodes(node_limit) if node_limit is not None else None) if c is not None]
    criterion = None if not crit else (crit[0] if len(crit) == 1 else AnyOf(*crit))
    div = inst.scenario.diversity
    bnb = BranchAndBound(inst)
    result = bnb.solve(stop=criterion, callbacks=callbacks, band=div.band,
                       band_limit=div.band_limit, collect_band=collect_band,
                       incumbent_actions=greedy_plan(inst))
    if result.status == Status.INFEASIBLE and explain:
        result.infeasibility = explain_infeasibility(inst)
    return result


class _FirstFeasible:
    def __call__(self, progress: Progress) -> bool:
        return progress.incumbent is not None


def _feasible(inst: Instance, must: set[int], floors: dict[int, float]) -> bool:
    s = inst.scenario
    goals = []
    for k, g in enumerate(s.goals):
        if k in floors or inst.must_attempt[k] or inst.in_payload[k]:
            goals.append(g.model_copy(update={"min_success": floors.get(k, 0.0)}))
        else:
            goals.append(g)
    cons = s.constraints.model_copy(update={
        "must_attempt": tuple(inst.goal_ids[k] for k in sorted(must))})
    variant = inst.with_scenario(s.model_copy(update={"goals": tuple(goals), "constraints": cons}))
    r = BranchAndBound(variant).solve(stop=_FirstFeasible(), incumbent_actions=greedy_plan(variant))
    return r.best is not None


def best_success_first(inst: Instance, g: int) -> float:
    """Best success of goal g if the robot did it first (after delivering a
    payload item when its hands are full): an upper bound for any plan."""
    G = inst.n_goals
    payload = [k for k in range(G) if inst.in_payload[k]]
    candidates: list[list[tuple[str, str]]] = []
    gid = inst.goal_ids[g]
    if inst.in_payload[g]:
        candidates.append([("place", gid)])
    elif len(payload) < inst.capacity:
        candidates.append([("pick", gid), ("place", gid)])
    else:
        for k in payload:
            candidates.append([("place", inst.goal_ids[k]), ("pick", gid), ("place", gid)])
    best = 0.0
    for acts in candidates:
        best = max(best, evaluate(inst, acts).success[gid])
    return best


def explain_infeasibility(inst: Instance) -> Infeasibility:
    """Which constraints cannot hold together (a deletion filter over the
    must-attempt and minimum-success constraints yields an irreducible set),
    with the best success reachable for each goal concerned."""
    ids = inst.goal_ids
    required = [k for k in range(inst.n_goals) if inst.must_attempt[k] or inst.in_payload[k]]
    atoms: list[tuple[str, int]] = [("must_attempt", k) for k in required if inst.must_attempt[k]]
    atoms += [("min_success", k) for k in required if inst.min_success[k] > EPS]

    def feasible(kept: list[tuple[str, int]]) -> bool:
        must = {k for kind, k in kept if kind == "must_attempt"}
        floors = {k: float(inst.min_success[k]) for kind, k in kept if kind == "min_success"}
        return _feasible(inst, must, floors)

    kept = list(atoms)
    for a in list(atoms):
        trial = [x for x in kept if x != a]
        if not feasible(trial):
            kept = trial
    goals = sorted({k for _, k in kept} | {k for k in required if inst.in_payload[k]
                                           and any(kind == "min_success" and kk == k for kind, kk in kept)})
    described = []
    for kind, k in kept:
        if kind == "must_attempt":
            described.append(f"must_attempt {ids[k]}")
        else:
            described.append(f"min_success {ids[k]} >= {inst.min_success[k]:.2f}")
    for k in required:
        if inst.in_payload[k] and any(kk == k for _, kk in kept):
            described.append(f"{ids[k]} is on the robot and must be delivered")
    best = {ids[k]: best_success_first(inst, k) for k in goals}
    parts = [f"{ids[k]} at most {best[ids[k]]:.2f}" for k in goals]
    if len(kept) == 1 and kept[0][0] == "min_success":
        k = kept[0][1]
        msg = (f"{ids[k]} cannot reach its minimum success {inst.min_success[k]:.2f}: "
               f"the best reachable is {best[ids[k]]:.2f} (delivering it first)")
    else:
        msg = ("these constraints cannot hold together: " + "; ".join(described)
               + ". Best success reachable, doing each goal first: " + ", ".join(parts))
    return Infeasibility(message=msg, constraints=described, best_success=best,
                         goals=[ids[k] for k in goals])
