#!/usr/bin/env python
"""Benchmark of the exact search (planner.search.solve) against an OR-Tools baseline.

Run from the repository root:

    .venv/bin/python bench/search.py [--quick] [--time-limit S] [--sizes 6,8,10,12,15] [--seeds 3]

Rows: the three case-study presets and seeded random instances
(``planner.presets.random_scenario``).  For each row the scenario is compiled
once (``Instance.build``, N world samples) and both solvers work on that same
instance, so both plans are scored by ``planner.plan.evaluate`` on the same
samples (common random numbers).

The OR-Tools baseline is the deterministic pickup-and-delivery problem with
time windows and optional goals on MEAN leg times (see ``ortools_plan``).  It
is a heuristic on a relaxed model, so the exact search must never be costlier
than the baseline's plan whenever that plan is feasible.

This prints plain-text tables and a PASS/MISS summary of the performance
targets.  It is a report, not a test: it always exits 0.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Optional


from tables import f_num, table  # bench/tables.py
from bnb_nodes import PeakMemory, peak_rss_mib, time_bytes_mib  # bench/bnb_nodes.py
from planner.plan import Evaluation, Instance, evaluate
from planner.presets import load_preset, random_scenario
from planner.samples import build_world
from planner.search import Callbacks, solve
from planner.search.bnb import _to_actions, greedy_plan
from planner.search.local import local_search

PRESETS = ("case-loose", "case-tight", "case-mixed")
COST_EPS = 1e-9  # tolerance when comparing costs
WIDE = (10.0, 25.0)  # window minutes of the wide family
BEST_KNOWN = os.path.join(os.path.dirname(os.path.abspath(__file__)), "best_known.json")
WITHIN = 0.01  # "time to within 1 % of the best known plan"


# ---------------------------------------------------------------------------
# Best known plans (bench/best_known.json), keyed family/goals/seed/N


def best_key(family: str, goals: int, seed: int, samples: int) -> str:
    return f"{family}/{goals}/{seed}/{samples}"


def load_best_known() -> dict:
    try:
        with open(BEST_KNOWN) as f:
            return json.load(f)
    except FileNotFoundError:
        return {}


def make_best_known(args) -> int:
    """A long local-search run per random row (and the B&B's plan if it is
    better), stored with how it was obtained."""
    known = load_best_known()
    todo = [("normal", n, s) for n in args.size_list for s in range(args.seeds)]
    todo += [("wide", n, s) for n in args.wide_list for s in range(args.seeds)]
    for fam, n, seed in todo:
        kw = {"window_minutes": WIDE} if fam == "wide" else {}
        sc = random_scenario(n, seed, samples=args.samples, **kw)
        inst = Instance.build(sc, build_world(sc, samples=args.samples))
        t0 = time.perf_counter()
        r = local_search(inst, [greedy_plan(inst)], time_limit=args.make_best_known)
        acts = _to_actions(inst, r.actions)
        ev = evaluate(inst, acts)
        assert ev.feasible and abs(ev.cost - r.cost) <= 1e-6 * max(1.0, ev.cost)
        key = best_key(fam, n, seed, args.samples)
        old = known.get(key)
        how = (f"planner.search.local.local_search from the greedy plan, "
               f"{args.make_best_known:g} s ({r.rounds} rounds, last improvement at "
               f"{r.improvements[-1][0]:.1f} s), seed {seed}; machine shared")
        if old is None or ev.cost < old["cost"] - 1e-9:
            known[key] = {"cost": ev.cost, "actions": fmt_actions(acts), "how": how}
        stored = "" if old is None else f" (stored before: {old['cost']:.4f})"
        print(f"{key}: {ev.cost:.4f} in {time.perf_counter() - t0:.1f} s{stored}",
              file=sys.stderr, flush=True)
        with open(BEST_KNOWN, "w") as f:
            json.dump(known, f, indent=1, sort_keys=True)
            f.write("\n")
    return 0


# ---------------------------------------------------------------------------
# Size of the plan space (section 4), for the "share of exhaustive" column


def exhaustive_count(inst: Instance) -> int:
    """Number of valid action sequences: every prefix node of the full
    enumeration tree, the empty sequence (the root) included.

    A sequence is valid per section 4: each goal picked at most once, placed
    only after it is picked (payload items count as picked), the load never
    above the capacity, no action on a must_skip goal.  must_attempt only
    restricts which sequences are complete plans, not which prefixes exist,
    so it is not applied.  The number of extensions of a node depends only on
    its (picked, placed) sets, so the count is memoised on them; nothing is
    evaluated."""
    G = inst.n_goals
    allowed = [g for g in range(G) if not inst.must_skip[g]]
    cap = inst.capacity
    picked0 = 0
    for g in range(G):
        if inst.in_payload[g]:
            picked0 |= 1 << g

    @lru_cache(maxsize=None)
    def count(picked: int, placed: int) -> int:
        load = picked.bit_count() - placed.bit_count()
        total = 1  # this node
        for g in allowed:
            bit = 1 << g
            if picked & bit:
                if not placed & bit:
                    total += count(picked, placed | bit)
            elif load < cap:
                total += count(picked | bit, placed)
        return total

    return count(picked0, 0)


# ---------------------------------------------------------------------------
# OR-Tools baseline

TIME_SCALE = 100  # OR-Tools works on integers: times in 1/100 s
COST_SCALE = 1000  # costs in 1/1000 of a cost unit


@dataclass
class OrToolsResult:
    actions: Optional[list[tuple[str, str]]]  # None: no solution
    seconds: float
    objective: Optional[float] = None  # OR-Tools' own (mean-time) objective, unscaled
    note: str = ""


def ortools_plan(inst: Instance, seconds: float, importance_arcs: bool = True) -> OrToolsResult:
    """The deterministic pickup-and-delivery baseline on mean leg times.

    Nodes: 0 is the depot (the robot's start); per goal not in must_skip a
    pickup node at the item's location (none when the item is in the initial
    payload) and a delivery node at its destination.

    * Pickup/delivery pairs on the one vehicle, pickup first.
    * Load dimension: +1 at a pickup, -1 at a delivery, capacity = robot
      capacity; the start cumul is fixed to the payload size, so payload
      deliveries (demand -1, no pickup) are ordinary nodes.
    * Time dimension: transit i -> j = service at i (pick_s / place_s) + mean
      travel time of the leg; the cumul of a node is when its action starts.
      Pickups: cumul >= available_at.  Deliveries: cumul in
      [t_min - place_s, t_max - place_s], i.e. arrival = cumul + place_s in
      [t_min, t_max]; slack on the dimension lets the robot wait, which gives
      the model's arrival = max(t + place_s, t_min).  The upper bound is hard:
      on a single deterministic world a late goal has success 0, which costs
      its full skip penalty plus the robot legs and breaks min_success, so it
      is never better than dropping the goal.
    * Optional goals: AddDisjunction([pickup, delivery], A * I(g) * e_h(g), 2)
      (penalised once); must_attempt goals and payload deliveries (which the
      model requires to be placed) are mandatory.
    * Arc cost: the model's robot cost of goal g is B * I(g) * robot_coef
      times the lengths of the moves right before g's pick and g's place,
      i.e. of the arcs INTO g's two nodes.  The arc cost i -> j is therefore
      B * robot_coef * I(goal of j) * dist(i, j), which is exact, not an
      approximation.  With ``importance_arcs=False`` (flag --plain-arcs) the
      importance-free distance B * robot_coef * dist(i, j) is used instead,
      an approximation of the model.  The route does not return to the depot:
      arcs into the end cost nothing and take no time.
    * What is approximated: mean leg times instead of the N samples (a goal is
      either on time or not), so the baseline ignores the risk of lateness
      and the human cost of partial success.
    """
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    t0 = time.perf_counter()
    G = inst.n_goals
    Tm = inst.world.T.mean(axis=2)
    dist = inst.world.dist
    ps, pl = inst.pick_s, inst.place_s
    st = inst.start_time

    if any(inst.in_payload[g] and inst.must_skip[g] for g in range(G)):
        return OrToolsResult(None, time.perf_counter() - t0,
                             note="a payload item's goal is in must_skip: it can never be placed")

    # node lists: (kind, goal, location, service, window lo, window hi, demand)
    kinds: list[Optional[str]] = [None]
    goal_of: list[int] = [-1]
    loc_of: list[int] = [inst.start]
    service: list[float] = [0.0]
    lo: list[float] = [st]
    hi: list[Optional[float]] = [st]
    demand: list[int] = [0]
    pairs: list[tuple[Optional[int], int, int]] = []  # (pickup node | None, delivery node, goal)
    for g in range(G):
        if inst.must_skip[g]:
            continue
        mandatory = bool(inst.must_attempt[g] or inst.in_payload[g])
        d_lo = max(inst.t_min[g] - pl, st)
        d_hi = inst.t_max[g] - pl
        p_lo = max(inst.avail[g], st)
        impossible = d_hi < d_lo or (not inst.in_payload[g] and p_lo > d_hi)
        if impossible:
            if mandatory:
                return OrToolsResult(None, time.perf_counter() - t0,
                                     note=f"{inst.goal_ids[g]}: empty time window but mandatory")
            continue  # can never be on time: dropped (its penalty is a constant)
        p_node = None
        if not inst.in_payload[g]:
            p_node = len(kinds)
            kinds.append("pick"); goal_of.append(g); loc_of.append(int(inst.item_loc[g]))
            service.append(ps); lo.append(p_lo); hi.append(None); demand.append(1)
        d_node = len(kinds)
        kinds.append("place"); goal_of.append(g); loc_of.append(int(inst.dest[g]))
        service.append(pl); lo.append(d_lo); hi.append(d_hi); demand.append(-1)
        pairs.append((p_node, d_node, g))

    n = len(kinds)
    horizon_s = max([st] + [h for h in hi if h is not None]) + 3600.0
    H = int(math.ceil(horizon_s * TIME_SCALE))
    weight = [1.0] * n
    if importance_arcs:
        weight = [1.0 if goal_of[k] < 0 else float(inst.importance[goal_of[k]]) for k in range(n)]
    coef = inst.B * inst.robot_coef
    cost_mat = [[0 if b == 0 else int(round(COST_SCALE * coef * weight[b] * dist[loc_of[a], loc_of[b]]))
                 for b in range(n)] for a in range(n)]
    time_mat = [[0 if b == 0 else int(round(TIME_SCALE * (service[a] + Tm[loc_of[a], loc_of[b]])))
                 for b in range(n)] for a in range(n)]

    manager = pywrapcp.RoutingIndexManager(n, 1, 0)
    routing = pywrapcp.RoutingModel(manager)
    solver = routing.solver()

    def cost_cb(i: int, j: int) -> int:
        return cost_mat[manager.IndexToNode(i)][manager.IndexToNode(j)]

    def time_cb(i: int, j: int) -> int:
        return time_mat[manager.IndexToNode(i)][manager.IndexToNode(j)]

    def demand_cb(i: int) -> int:
        return demand[manager.IndexToNode(i)]

    cost_idx = routing.RegisterTransitCallback(cost_cb)
    routing.SetArcCostEvaluatorOfAllVehicles(cost_idx)
    time_idx = routing.RegisterTransitCallback(time_cb)
    routing.AddDimension(time_idx, H, H, False, "Time")
    tdim = routing.GetDimensionOrDie("Time")
    dem_idx = routing.RegisterUnaryTransitCallback(demand_cb)
    routing.AddDimensionWithVehicleCapacity(dem_idx, 0, [inst.capacity], False, "Load")
    ldim = routing.GetDimensionOrDie("Load")
    ldim.CumulVar(routing.Start(0)).SetValue(int(inst.in_payload.sum()))
    start_t = int(round(st * TIME_SCALE))
    tdim.CumulVar(routing.Start(0)).SetRange(start_t, start_t)
    for k in range(1, n):
        idx = manager.NodeToIndex(k)
        a = int(math.ceil(lo[k] * TIME_SCALE - 1e-6))
        b = H if hi[k] is None else int(math.floor(hi[k] * TIME_SCALE + 1e-6))
        tdim.CumulVar(idx).SetRange(a, b)
    for p_node, d_node, g in pairs:
        di = manager.NodeToIndex(d_node)
        members = [di]
        if p_node is not None:
            pi = manager.NodeToIndex(p_node)
            members = [pi, di]
            routing.AddPickupAndDelivery(pi, di)
            solver.Add(routing.VehicleVar(pi) == routing.VehicleVar(di))
            # both windows are compatible (checked above), so this also holds
            # when the pair is dropped
            solver.Add(tdim.CumulVar(pi) <= tdim.CumulVar(di))
        if not (inst.must_attempt[g] or inst.in_payload[g]):
            penalty = int(round(COST_SCALE * float(inst.skip_cost[g])))
            routing.AddDisjunction(members, max(penalty, 1), len(members),
                                   routing.PENALIZE_ONCE)

    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH)
    params.time_limit.FromMilliseconds(max(1, int(round(seconds * 1000))))
    sol = routing.SolveWithParameters(params)
    if sol is None:
        return OrToolsResult(None, time.perf_counter() - t0, note="OR-Tools found no solution")
    actions: list[tuple[str, str]] = []
    idx = sol.Value(routing.NextVar(routing.Start(0)))
    while not routing.IsEnd(idx):
        k = manager.IndexToNode(idx)
        actions.append((kinds[k], inst.goal_ids[goal_of[k]]))
        idx = sol.Value(routing.NextVar(idx))
    return OrToolsResult(actions, time.perf_counter() - t0,
                         objective=sol.ObjectiveValue() / COST_SCALE)


# ---------------------------------------------------------------------------
# Rows


@dataclass
class Row:
    name: str
    kind: str  # "preset" or "random"
    goals: int
    seed: Optional[int]
    time_limit: float
    nodes: int = 0
    bnb_s: float = 0.0
    status: str = ""
    gap: Optional[float] = None
    first_inc_s: Optional[float] = None
    bnb_eval: Optional[Evaluation] = None
    exhaustive: Optional[int] = None
    ort: Optional[OrToolsResult] = None
    ort_eval: Optional[Evaluation] = None
    notes: list[str] = field(default_factory=list)
    family: str = ""  # "normal" or "wide" for random rows
    best_known: Optional[float] = None  # least cost known (bench/best_known.json, this run)
    best_known_src: str = ""
    times_mib: Optional[float] = None  # most MiB of sample times the B&B's nodes held at once
    peak_mib: Optional[float] = None  # most memory its processes held at once (PeakMemory)
    added_mib: Optional[float] = None  # that over what the bench's process held before
    trace: list[tuple[float, float]] = field(default_factory=list)  # (s, incumbent cost)
    base: Optional[dict] = None  # the same row with solve(local_search=False)

    @property
    def t_within(self) -> Optional[float]:
        return time_within(self.trace, self.best_known)

    @property
    def vs_best(self) -> Optional[float]:
        return excess(self.bnb_cost, self.best_known)

    @property
    def bnb_cost(self) -> Optional[float]:
        return self.bnb_eval.cost if self.bnb_eval is not None else None

    @property
    def ort_cost(self) -> Optional[float]:
        return self.ort_eval.cost if self.ort_eval is not None else None

    @property
    def cost_ratio(self) -> Optional[float]:
        b, o = self.bnb_cost, self.ort_cost
        if b is None or o is None:
            return None
        if o <= COST_EPS:
            return 1.0 if b <= COST_EPS else math.inf
        return b / o

    @property
    def ort_feasible(self) -> Optional[bool]:
        return None if self.ort_eval is None else self.ort_eval.feasible


def time_within(trace: list[tuple[float, float]], best: Optional[float]) -> Optional[float]:
    """When the incumbent first came within WITHIN of the best known cost."""
    if best is None:
        return None
    for t, c in trace:
        if c <= best * (1.0 + WITHIN) + COST_EPS:
            return t
    return None


def excess(cost: Optional[float], best: Optional[float]) -> Optional[float]:
    if cost is None or best is None:
        return None
    return (cost - best) / best if best > COST_EPS else 0.0


def timed_solve(inst: Instance, limit: float, **kw):
    """solve() with the time of every incumbent (wall clock from the call)."""
    trace: list[tuple[float, float]] = []

    class Rec(Callbacks):
        def on_incumbent(self, cost, progress):
            trace.append((time.perf_counter() - t0, float(cost)))

    with PeakMemory() as mem:
        t0 = time.perf_counter()
        r = solve(inst, time_limit=limit, callbacks=Rec(), **kw)
    if r.best is not None and (not trace or r.best.cost < trace[-1][1] - COST_EPS):
        trace.append((time.perf_counter() - t0, r.best.cost))
    return r, trace, mem


def run_row(row: Row, scenario, args) -> Row:
    world = build_world(scenario, samples=args.samples)
    inst = Instance.build(scenario, world)  # built once: both solvers, same samples
    if args.baseline:
        kw = {"partner": False} if args.baseline_partner else {"local_search": False}
        b, btrace, _ = timed_solve(inst, row.time_limit, **kw)
        row.base = {"status": b.status.value, "s": b.elapsed_s, "nodes": b.nodes, "gap": b.gap,
                    "cost": b.best.cost if b.best else None, "trace": btrace}
    r, row.trace, mem = timed_solve(inst, row.time_limit)
    row.peak_mib, row.added_mib = mem.mib, mem.added_mib
    known = load_best_known().get(best_key(row.family, row.goals, row.seed, args.samples)) \
        if row.family else None
    cands = [(c, src) for c, src in (
        (known["cost"] if known else None, "stored"),
        (r.best.cost if r.best else None, "this run"),
        (row.base["cost"] if row.base else None, "this run (baseline)")) if c is not None]
    if cands:
        row.best_known, row.best_known_src = min(cands, key=lambda x: x[0])
        if known and row.best_known < known["cost"] - 1e-9:
            row.notes.append(f"beat the stored best known {known['cost']:.4f} "
                             f"with {row.best_known:.4f} ({row.best_known_src})")
    if row.base:
        row.base["t_within"] = time_within(row.base["trace"], row.best_known)
    row.nodes, row.bnb_s, row.status = r.nodes, r.elapsed_s, r.status.value
    row.gap, row.first_inc_s, row.bnb_eval = r.gap, r.first_incumbent_s, r.best
    row.times_mib = time_bytes_mib(r)
    if r.best is not None and not r.best.feasible:
        row.notes.append("B&B plan is NOT feasible: " + "; ".join(r.best.violations))
    if inst.n_goals <= args.exhaustive_upto:
        row.exhaustive = exhaustive_count(inst)
    row.ort = ortools_plan(inst, args.ortools_seconds, importance_arcs=not args.plain_arcs)
    if row.ort.actions is not None:
        row.ort_eval = evaluate(inst, row.ort.actions)
        if not row.ort_eval.feasible:
            row.notes.append("OR-Tools plan infeasible on the samples: "
                             + "; ".join(row.ort_eval.violations))
    elif row.ort.note:
        row.notes.append(row.ort.note)
    b, o = row.bnb_cost, row.ort_cost
    if b is not None and o is not None and row.ort_feasible and b > o + COST_EPS * max(1.0, abs(o)):
        row.notes.append(
            f"OR-Tools BEATS B&B on cost ({o:.6f} < {b:.6f}, B&B status {row.status}): "
            f"possible planner bug.\n      B&B actions:      {fmt_actions(row.bnb_eval.actions)}"
            f"\n      OR-Tools actions: {fmt_actions(row.ort_eval.actions)}")
    if r.best is None:
        row.notes.append(f"B&B returned no plan (status {row.status})")
    return row


def fmt_actions(actions) -> str:
    return ",".join(f"{k}:{g}" for k, g in actions) or "(empty plan)"


# ---------------------------------------------------------------------------
# Formatting: bench/tables.py


def main_table(rows: list[Row]) -> str:
    headers = ["instance", "goals", "nodes", "B&B s", "status", "gap", "1st inc s",
               "B&B cost", "t 1% s", "vs best", "share of exh.", "OR cost", "cost ratio", "OR s",
               "time ratio", "OR feasible", "times MiB", "peak MiB", "+MiB"]
    body = []
    for r in rows:
        share = "-"
        if r.exhaustive:
            share = f"{100.0 * r.nodes / r.exhaustive:.2f}% of {r.exhaustive}"
        feas = "-" if r.ort_feasible is None else ("yes" if r.ort_feasible else "no")
        ort_s = r.ort.seconds if r.ort is not None else None
        tratio = r.bnb_s / ort_s if ort_s else None
        body.append([
            r.name, str(r.goals), str(r.nodes), f_num(r.bnb_s, ".3f"), r.status,
            f_num(r.gap, ".4f"), f_num(r.first_inc_s, ".5f"), f_num(r.bnb_cost, ".3f"),
            f_num(r.t_within, ".2f"), pct(r.vs_best), share,
            f_num(r.ort_cost, ".3f"), f_num(r.cost_ratio, ".4f"), f_num(ort_s, ".2f"),
            f_num(tratio, ".3f"), feas, f_num(r.times_mib, ".0f"), f_num(r.peak_mib, ".0f"),
            f_num(r.added_mib, ".0f"),
        ])
    return table(headers, body, right={1, 2, 3, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 16, 17, 18})


def pct(x: Optional[float]) -> str:
    return "-" if x is None else f"{100.0 * x:+.2f}%"


def ab_table(rows: list[Row]) -> str:
    """Before (solve without the local search) and after, same process, same instance."""
    headers = ["instance", "cap s", "before: status", "s", "gap", "t 1% s", "vs best",
               "after: status", "s", "gap", "t 1% s", "vs best", "best known"]
    body = []
    for r in rows:
        if r.base is None:
            continue
        b = r.base
        body.append([r.name, f"{r.time_limit:g}", b["status"], f_num(b["s"], ".2f"),
                     f_num(b["gap"], ".4f"), f_num(b["t_within"], ".2f"),
                     pct(excess(b["cost"], r.best_known)), r.status, f_num(r.bnb_s, ".2f"),
                     f_num(r.gap, ".4f"), f_num(r.t_within, ".2f"), pct(r.vs_best),
                     f"{f_num(r.best_known, '.3f')} ({r.best_known_src})"])
    return table(headers, body, right={1, 3, 4, 5, 6, 8, 9, 10, 11})


def summary(rows: list[Row], sizes: list[int]) -> str:
    out: list[list[str]] = []

    def add(target: str, measured: str, ok: Optional[bool]) -> None:
        out.append([target, measured, "n/a" if ok is None else ("PASS" if ok else "MISS")])

    for r in rows:
        if r.kind == "preset":
            ok = r.status == "optimal" and r.bnb_s <= 0.2
            add(f"{r.name}: proven optimal <= 0.2 s", f"{r.status}, {r.bnb_s:.3f} s", ok)

    def by_size(n: int, kind: str = "random") -> list[Row]:
        return [r for r in rows if r.kind == kind and r.goals == n]

    for kind, n, limit in (("random", 10, 10.0), ("random", 12, 60.0),
                           ("wide", 10, 10.0), ("wide", 12, 60.0)):
        rs = by_size(n, kind)
        family = "random" if kind == "random" else "random wide-window"
        target = f"{family} {n} goals: proven optimal <= {limit:g} s"
        if kind == "wide" and not rs:
            continue
        if not rs:
            add(target, "not run", None)
            continue
        n_opt = sum(r.status == "optimal" for r in rs)
        slow = max(rs, key=lambda r: r.bnb_s)
        ok = all(r.status == "optimal" and r.bnb_s <= limit for r in rs)
        add(target, f"{n_opt}/{len(rs)} optimal; slowest {slow.bnb_s:.2f} s ({slow.name}, "
                    f"{slow.status})", ok)

    rs = by_size(15)
    target = "random 15 goals: first incumbent <= 0.1 s, gap reported"
    if not rs:
        add(target, "not run", None)
    else:
        fis = [r.first_inc_s for r in rs]
        worst = max((x for x in fis if x is not None), default=None)
        gaps = ", ".join(f"{r.name} {r.status} gap {f_num(r.gap, '.4f')} in {r.bnb_s:.1f} s"
                         for r in rs)
        ok = all(x is not None and x <= 0.1 for x in fis) and all(r.gap is not None for r in rs)
        add(target, f"first incumbent at most {f_num(worst, '.5f')} s; {gaps}", ok)

    # issue 10's proof targets on the wide family
    for n, limit in ((10, 3.0), (12, 20.0), (15, 120.0)):
        rs = by_size(n, "wide")
        target = f"wide-window {n} goals: proven optimal <= {limit:g} s on each seed (issue 10)"
        if not rs:
            add(target, "not run", None)
            continue
        slow = max(rs, key=lambda r: r.bnb_s if r.status == "optimal" else math.inf)
        n_opt = sum(r.status == "optimal" for r in rs)
        times = ", ".join(f"{r.bnb_s:.1f}" if r.status == "optimal" else f"not proven ({r.status}, "
                          f"gap {f_num(r.gap, '.4f')})" for r in rs)
        add(target, f"{n_opt}/{len(rs)} proven; s: {times}",
            all(r.status == "optimal" and r.bnb_s <= limit for r in rs))

    mibs = [(r.times_mib, r.name) for r in rows if r.times_mib is not None]
    if mibs:
        worst, name = max(mibs)
        add("sample times held by any search <= 2048 MiB (issue 10)",
            f"most {worst:.0f} MiB ({name})", worst <= 2048)
    peaks = [(r.added_mib, r.peak_mib, r.name) for r in rows if r.added_mib is not None]
    if peaks:
        worst, whole, name = max(peaks)
        add("peak memory of any search <= 2048 MiB (issue 10)",
            f"most {worst:.0f} MiB ({name}: its processes' peak over what the bench's process "
            f"held before, {whole:.0f} MiB with it)", worst <= 2048)

    for fam, kind in (("random", "random"), ("random wide-window", "wide")):
        rs = by_size(20, kind)
        target = f"{fam} 20 goals: within 1 % of the best known plan <= 5 s, gap reported"
        if not rs:
            add(target, "not run", None)
            continue
        ts = [r.t_within for r in rs]
        worst = None if any(t is None for t in ts) else max(ts)
        gaps = ", ".join(f"{r.name} gap {f_num(r.gap, '.4f')} vs best {pct(r.vs_best)}"
                         for r in rs)
        add(target, f"worst {f_num(worst, '.2f')} s; {gaps}",
            worst is not None and worst <= 5.0)

    comparable = [r for r in rows if r.ort_feasible and r.bnb_cost is not None]
    target = "B&B never costlier than a feasible OR-Tools plan"
    if not comparable:
        add(target, "no feasible OR-Tools plan to compare with", None)
    else:
        worst = max(comparable, key=lambda r: r.cost_ratio)
        beaten = [r.name for r in comparable
                  if r.bnb_cost > r.ort_cost + COST_EPS * max(1.0, abs(r.ort_cost))]
        infeas = [r.name for r in rows if r.ort_feasible is False]
        none = [r.name for r in rows if r.ort is not None and r.ort.actions is None]
        measured = (f"{len(comparable)} rows compared; worst ratio {worst.cost_ratio:.4f} "
                    f"({worst.name})")
        if beaten:
            measured += f"; costlier on {', '.join(beaten)}"
        if infeas:
            measured += f"; OR plan infeasible (not compared): {', '.join(infeas)}"
        if none:
            measured += f"; OR no solution: {', '.join(none)}"
        add(target, measured, not beaten)
    return table(["target", "measured", "result"], out, right=set())


# ---------------------------------------------------------------------------


def parse_args(argv: Optional[list[str]] = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="smoke run: sizes 6,8 and one seed (presets included)")
    p.add_argument("--sizes", default="6,8,10,12,15,20",
                   help="goal counts of the random rows (default 6,8,10,12,15,20)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per size: 0..SEEDS-1 (default 3)")
    p.add_argument("--wide-sizes", default="10,12,15,20",
                   help="goal counts of the harder family with 10 to 25 minute windows "
                        "(default 10,12,15,20; empty for none)")
    p.add_argument("--time-limit", type=float, default=60.0,
                   help="B&B time limit in s for rows of 15 or more goals (default 60)")
    p.add_argument("--base-time-limit", type=float, default=120.0,
                   help="B&B time limit in s for all other rows (default 120)")
    p.add_argument("--ortools-seconds", type=float, default=2.0,
                   help="OR-Tools guided local search time limit in s (default 2)")
    p.add_argument("--samples", type=int, default=1000, help="world samples N (default 1000)")
    p.add_argument("--exhaustive-upto", type=int, default=6,
                   help="count the exhaustive tree only up to this many goals (default 6)")
    p.add_argument("--plain-arcs", action="store_true",
                   help="OR-Tools arc cost without the goals' importance (an approximation)")
    p.add_argument("--no-presets", action="store_true", help="skip the case-study rows")
    p.add_argument("--baseline", action="store_true",
                   help="also run every row with solve(local_search=False) in the same "
                        "process and print the before/after table")
    p.add_argument("--baseline-partner", action="store_true",
                   help="with --baseline: the baseline is solve(partner=False), the branch "
                        "and bound without its forked partner, instead")
    p.add_argument("--make-best-known", type=float, default=None, metavar="S",
                   help="instead of the benchmark: run the local search S s on every random "
                        "row and store the best plans in bench/best_known.json")
    a = p.parse_args(argv)
    a.size_list = [int(s) for s in a.sizes.split(",") if s.strip()]
    a.wide_list = [int(s) for s in a.wide_sizes.split(",") if s.strip()]
    if a.quick:
        a.size_list = [6, 8]
        a.wide_list = []
        a.seeds = 1
    return a


def main(argv: Optional[list[str]] = None) -> int:
    args = parse_args(argv)
    if args.make_best_known is not None:
        return make_best_known(args)
    plan: list[tuple[Row, object]] = []
    if not args.no_presets:
        for name in PRESETS:
            sc = load_preset(name)
            plan.append((Row(name, "preset", len(sc.goals), None, args.base_time_limit), sc))
    for n in args.size_list:
        for seed in range(args.seeds):
            sc = random_scenario(n, seed, samples=args.samples)
            lim = args.time_limit if n >= 15 else args.base_time_limit
            plan.append((Row(f"random-{n}-{seed}", "random", n, seed, lim, family="normal"), sc))
    for n in args.wide_list:
        for seed in range(args.seeds):
            sc = random_scenario(n, seed, samples=args.samples, window_minutes=WIDE)
            lim = args.time_limit if n >= 12 else args.base_time_limit
            plan.append((Row(f"wide-{n}-{seed}", "wide", n, seed, lim, family="wide"), sc))

    t_all = time.perf_counter()
    rows: list[Row] = []
    for k, (row, sc) in enumerate(plan, 1):
        print(f"[{k}/{len(plan)}] {row.name} (limit {row.time_limit:g} s) ...",
              file=sys.stderr, flush=True)
        rows.append(run_row(row, sc, args))
        print(f"    B&B {row.status} {row.bnb_s:.2f} s, cost {f_num(row.bnb_cost, '.3f')}; "
              f"OR-Tools cost {f_num(row.ort_cost, '.3f')}", file=sys.stderr, flush=True)

    arcs = "importance-free arcs (approximation)" if args.plain_arcs else "importance-weighted arcs"
    print(f"Fetchwise search benchmark: N = {args.samples} samples; B&B limit "
          f"{args.base_time_limit:g} s ({args.time_limit:g} s for >= 15 goals); OR-Tools "
          f"PATH_CHEAPEST_ARC + GUIDED_LOCAL_SEARCH {args.ortools_seconds:g} s on mean "
          f"leg times, {arcs}")
    print()
    print(main_table(rows))
    print()
    print("Targets")
    print()
    print(summary(rows, args.size_list))
    if args.baseline:
        print()
        before = ("solve(partner=False)", "solve() with its partner") if args.baseline_partner \
            else ("solve(local_search=False)", "solve() with the local search")
        print(f"Before ({before[0]}) and after ({before[1]}), "
              "same process, same instances; 't 1% s': first incumbent within 1 % of the best "
              "known plan (bench/best_known.json or this run's, whichever is cheaper); "
              "'vs best': the answer at the cap over the best known")
        print()
        print(ab_table(rows))
    notes = [(r.name, n) for r in rows for n in r.notes]
    if notes:
        print()
        print("Notes")
        for name, n in notes:
            print(f"  {name}: {n}")
    print()
    print(f"total wall time {time.perf_counter() - t_all:.1f} s; peak resident memory "
          f"{peak_rss_mib():.0f} MiB (whole run, this process's peak plus its largest "
          f"child's: pages shared after a fork count twice); times MiB: the most the "
          f"search's nodes held in sample times; peak MiB: the most this process and the "
          f"search's processes held at once while it ran (their Pss, a shared page once, "
          f"sampled at most 2 % of a core, at least 50 ms apart, the freed heap given back before each search); +MiB: "
          f"that over what this process held before the search")
    return 0


if __name__ == "__main__":
    sys.exit(main())
