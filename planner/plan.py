"""Plans: actions, evaluation on the world samples, and the task-plan expansion.

Sections 4 and 5 of the planning model.  A plan is a sequence of actions
``("pick", goal_id)`` and ``("place", goal_id)``.  :class:`Instance` compiles a
scenario and its world samples into arrays once; :func:`evaluate` runs a plan
in every sample at once (vectorised over the N samples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from .samples import World, build_world
from .scenario import Problem, Scenario, ScenarioError, effective_min_success

PICK = "pick"
PLACE = "place"
Action = tuple[str, str]

EPS = 1e-9
SUCCESS_TOL = 0.005  # success changes smaller than half a percent are not shown
Z95 = 1.959963984540054  # the standard normal's 97.5th percentile


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The 95 % Wilson score interval of a share estimated from ``successes``
    out of ``n`` samples (unlike the normal approximation it stays inside
    [0, 1] and is not empty at 0 or n)."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    lo = 0.0 if successes <= 0 else max(0.0, centre - half)
    hi = 1.0 if successes >= n else min(1.0, centre + half)
    return (lo, hi)


class PlanError(ScenarioError):
    """An action list that cannot be read (unknown goal, unknown kind)."""


@dataclass(frozen=True, eq=False)
class Instance:
    """A scenario compiled for evaluation and search: arrays indexed by goal."""

    scenario: Scenario
    world: World
    goal_ids: tuple[str, ...]
    item_loc: np.ndarray  # (G,) location index of each goal's item
    dest: np.ndarray  # (G,) location index of each goal's destination
    avail: np.ndarray
    t_min: np.ndarray
    t_max: np.ndarray
    importance: np.ndarray
    e_h: np.ndarray  # human effort of each goal
    min_success: np.ndarray
    must_attempt: np.ndarray  # bool (G,)
    must_skip: np.ndarray  # bool (G,)
    in_payload: np.ndarray  # bool (G,)
    start: int
    start_time: float
    capacity: int
    pick_s: float
    place_s: float
    A: float
    B: float
    robot_coef: float

    @classmethod
    def build(cls, scenario: Scenario, world: World | None = None) -> "Instance":
        if world is None:
            world = build_world(scenario)
        loc = {lid: k for k, lid in enumerate(world.location_ids)}
        items = {it.id: it for it in scenario.items}
        goals = scenario.goals
        dist = world.dist
        item_loc = np.array([loc[items[g.item].location] for g in goals], dtype=np.int64)
        dest = np.array([loc[g.destination] for g in goals], dtype=np.int64)
        d_h = dist[dest, item_loc] + dist[item_loc, dest]
        e_h = np.array([
            g.human_effort if g.human_effort is not None else scenario.cost.human_coef * d * d
            for g, d in zip(goals, d_h)
        ], dtype=float)
        ids = tuple(g.id for g in goals)
        c = scenario.constraints
        payload = set(scenario.robot.payload)
        return cls(
            scenario=scenario,
            world=world,
            goal_ids=ids,
            item_loc=item_loc,
            dest=dest,
            avail=np.array([items[g.item].available_at for g in goals], dtype=float),
            t_min=np.array([g.t_min for g in goals], dtype=float),
            t_max=np.array([g.t_max for g in goals], dtype=float),
            importance=np.array([g.importance for g in goals], dtype=float),
            e_h=e_h,
            min_success=np.array([effective_min_success(scenario, g) for g in goals], dtype=float),
            must_attempt=np.array([g in c.must_attempt for g in ids], dtype=bool),
            must_skip=np.array([g in c.must_skip for g in ids], dtype=bool),
            in_payload=np.array([g.item in payload for g in goals], dtype=bool),
            start=loc[scenario.robot.start],
            start_time=float(scenario.robot.start_time),
            capacity=int(scenario.robot.capacity),
            pick_s=float(scenario.robot.pick_s),
            place_s=float(scenario.robot.place_s),
            A=float(scenario.cost.A),
            B=float(scenario.cost.B),
            robot_coef=float(scenario.cost.robot_coef),
        )

    def with_scenario(self, scenario: Scenario) -> "Instance":
        """The same world samples (common random numbers) for a variant that
        changes only goals, constraints or cost, never the floor or the robot."""
        return Instance.build(scenario, self.world)

    @property
    def n_goals(self) -> int:
        return len(self.goal_ids)

    @property
    def n_samples(self) -> int:
        return self.world.n_samples

    def goal_index(self, goal_id: str) -> int:
        try:
            return self.goal_ids.index(goal_id)
        except ValueError:
            raise PlanError([Problem("actions", f"unknown goal {goal_id!r}")]) from None

    @property
    def skip_cost(self) -> np.ndarray:
        """What a skipped goal costs: A * I(g) * e_h(g)."""
        return self.A * self.importance * self.e_h

    @property
    def robot_weight(self) -> np.ndarray:
        """Cost of one metre driven for goal g: B * I(g) * robot_coef."""
        return self.B * self.importance * self.robot_coef


@dataclass
class Evaluation:
    """A plan evaluated on the samples: section 11's plan object, and more."""

    actions: list[Action]
    attempted: list[str]
    skipped: list[str]
    cost: float
    human_cost: float
    robot_cost: float
    success: dict[str, float]
    feasible: bool
    violations: list[str]
    arrival: dict[str, np.ndarray] = field(repr=False, default_factory=dict)
    robot_distance: dict[str, float] = field(default_factory=dict)
    n_samples: int = 0
    # 95 % Wilson interval of each goal's success over the samples ((0, 0) when skipped)
    success_interval: dict[str, tuple[float, float]] = field(default_factory=dict)
    median_late: list[str] = field(default_factory=list)  # median arrival after t_max

    def key(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        return tuple(self.attempted), tuple(sorted(self.skipped))

    def to_dict(self, *, with_feasibility: bool = False) -> dict[str, Any]:
        d: dict[str, Any] = {
            "attempted": list(self.attempted),
            "skipped": list(self.skipped),
            "actions": [list(a) for a in self.actions],
            "cost": self.cost,
            "human_cost": self.human_cost,
            "robot_cost": self.robot_cost,
            "success": dict(self.success),
            "samples": self.n_samples,
            "success_interval": {g: list(ci) for g, ci in self.success_interval.items()},
            "median_late": list(self.median_late),
        }
        if with_feasibility:
            d["feasible"] = self.feasible
            d["violations"] = list(self.violations)
        return d


def parse_actions(text: str) -> list[Action]:
    """``pick:g1,pick:g2,place:g2,place:g1`` -> [("pick", "g1"), ...]."""
    out: list[Action] = []
    text = text.strip()
    if not text:
        return out
    for k, part in enumerate(text.split(",")):
        kind, sep, gid = part.strip().partition(":")
        kind = kind.strip().lower()
        if not sep or kind not in (PICK, PLACE) or not gid.strip():
            raise PlanError([Problem(f"actions[{k}]",
                                     f"{part.strip()!r} is not pick:GOAL or place:GOAL")])
        out.append((kind, gid.strip()))
    return out


def _check_actions(inst: Instance, actions: Sequence[Action]) -> list[tuple[int, int]]:
    coded = []
    problems = []
    for k, a in enumerate(actions):
        if len(a) != 2 or a[0] not in (PICK, PLACE):
            problems.append(Problem(f"actions[{k}]", f"{a!r} is not (pick|place, goal)"))
            continue
        if a[1] not in inst.goal_ids:
            problems.append(Problem(f"actions[{k}]", f"unknown goal {a[1]!r}"))
            continue
        coded.append((0 if a[0] == PICK else 1, inst.goal_ids.index(a[1])))
    if problems:
        raise PlanError(problems)
    return coded


@dataclass
class Trace:
    """Per action: where the robot went and when, in every sample."""

    loc_before: list[int]
    loc_after: list[int]
    t_move_end: list[np.ndarray]  # after the move
    t_ready: list[np.ndarray]  # after waiting (pick: available_at; place: t_min)
    t_end: list[np.ndarray]  # after the action (place: the item's arrival)
    load_after: list[int]


def _check_rules(inst: Instance, coded: Sequence[tuple[int, int]]) -> tuple[list[bool], list[str]]:
    """Which actions are valid (a pick of a goal not on the robot, a place of
    one on it), and every rule of section 4 the plan breaks."""
    ids = inst.goal_ids
    violations: list[str] = []
    valid: list[bool] = []
    picked = inst.in_payload.copy()
    carried = inst.in_payload.copy()
    placed = np.zeros(inst.n_goals, dtype=bool)
    load = int(carried.sum())
    for k, (kind, g) in enumerate(coded):
        gid = ids[g]
        if inst.must_skip[g]:
            violations.append(f"action {k + 1}: {gid} is in must_skip")
        if kind == 0:
            ok = not picked[g]
            if not ok:
                what = "is already on the robot" if inst.in_payload[g] else "is picked twice"
                violations.append(f"action {k + 1}: {gid} {what}")
            else:
                picked[g] = carried[g] = True
                load += 1
                if load > inst.capacity:
                    violations.append(f"action {k + 1}: picking {gid} makes the load {load}, "
                                      f"above the capacity {inst.capacity}")
        else:
            ok = bool(carried[g])
            if not ok:
                why = "placed twice" if placed[g] else "placed before it is picked"
                violations.append(f"action {k + 1}: {gid} is {why}")
            else:
                carried[g] = False
                placed[g] = True
                load -= 1
        valid.append(ok)
    for g in range(inst.n_goals):
        if carried[g]:
            violations.append(f"{ids[g]} is picked but never placed")
        if inst.must_attempt[g] and not placed[g]:
            violations.append(f"{ids[g]} is in must_attempt but not placed")
    return valid, violations


def simulate(inst: Instance, coded: Sequence[tuple[int, int]],
             valid: Optional[Sequence[bool]] = None) -> Trace:
    """Times of every action in every sample; the load changes only with the
    valid actions (see ``_check_rules``)."""
    if valid is None:
        valid = _check_rules(inst, coded)[0]
    N = inst.n_samples
    T = inst.world.T
    loc = inst.start
    t = np.full(N, inst.start_time)
    load = int(inst.in_payload.sum())
    tr = Trace([], [], [], [], [], [])
    for (kind, g), ok in zip(coded, valid):
        target = int(inst.item_loc[g] if kind == 0 else inst.dest[g])
        tr.loc_before.append(loc)
        t = t + T[loc, target]
        tr.t_move_end.append(t)
        if kind == 0:
            ready = np.maximum(t, inst.avail[g])
            end = ready + inst.pick_s
            load += ok
        else:
            # t = max(t + place_s, t_min): the robot waits when early
            end = np.maximum(t + inst.place_s, inst.t_min[g])
            ready = end - inst.place_s
            ready = np.maximum(ready, t)
            load -= ok
        tr.t_ready.append(ready)
        tr.t_end.append(end)
        tr.load_after.append(load)
        tr.loc_after.append(target)
        loc = target
        t = end
    return tr


def evaluate(inst: Instance, actions: Sequence[Action]) -> Evaluation:
    """Cost, human and robot parts, success per goal, feasibility, violations.

    A goal counts as attempted when a valid place delivers it; its success is
    read at that place, and its robot distance is the legs before its valid
    pick and place."""
    coded = _check_actions(inst, actions)
    ids = inst.goal_ids
    G = inst.n_goals
    valid, violations = _check_rules(inst, coded)
    tr = simulate(inst, coded, valid)
    N = inst.n_samples
    dist = inst.world.dist
    success = np.zeros(G)
    hits = np.zeros(G, dtype=np.int64)
    placed = np.zeros(G, dtype=bool)
    placed_order: list[int] = []
    arrival: dict[str, np.ndarray] = {}
    leg = np.zeros(G)
    for k, ((kind, g), ok) in enumerate(zip(coded, valid)):
        if not ok:
            continue
        leg[g] += dist[tr.loc_before[k], tr.loc_after[k]]
        if kind == 1:
            placed[g] = True
            placed_order.append(g)
            arrival[ids[g]] = tr.t_end[k]
            hits[g] = np.count_nonzero(tr.t_end[k] <= inst.t_max[g])
            success[g] = hits[g] / N
    for g in placed_order:
        if success[g] < inst.min_success[g] - EPS:
            violations.append(
                f"{ids[g]}: success {success[g]:.3f} is below its minimum {inst.min_success[g]:.3f}")
    human = float(np.sum(inst.skip_cost * (1.0 - success)))
    robot = float(np.sum((inst.robot_weight * leg)[placed]))
    return Evaluation(
        actions=[(PICK if kind == 0 else PLACE, ids[g]) for kind, g in coded],
        attempted=[ids[g] for g in placed_order],
        skipped=[ids[g] for g in range(G) if not placed[g]],
        cost=human + robot,
        human_cost=human,
        robot_cost=robot,
        success={ids[g]: float(success[g]) for g in range(G)},
        feasible=not violations,
        violations=violations,
        arrival=arrival,
        robot_distance={ids[g]: float(leg[g]) for g in placed_order},
        n_samples=N,
        success_interval={ids[g]: wilson_interval(int(hits[g]), N) if placed[g] else (0.0, 0.0)
                          for g in range(G)},
        median_late=[ids[g] for g in placed_order
                     if float(np.median(arrival[ids[g]])) > inst.t_max[g]],
    )


# ---------------------------------------------------------------------------
# The task plan shown to people (paper Fig. 7)

PCTS = (10, 50, 90)


def _pct(x: np.ndarray) -> list[float]:
    return [float(v) for v in np.percentile(x, PCTS)]


def task_plan(inst: Instance, actions: Sequence[Action]) -> list[dict[str, Any]]:
    """Expand a plan into move / wait / pick / place steps.

    Each step has ``kind``, ``goal``, ``item`` and ``item_name``,
    ``location`` and ``location_name``, the 10th/50th/90th percentile of its
    start time (``s_p10``, ``s_p50``, ``s_p90``) and of its end time over the
    samples (``t_p10``, ``t_p50``, ``t_p90``) and ``load`` after it; a move
    also has ``from``, ``to`` (and their names), ``distance_m`` and its
    ``path`` (cell centres in metres); a wait has the share of samples in
    which the robot waits at all; a place its success and window."""
    coded = _check_actions(inst, actions)
    tr = simulate(inst, coded)
    s = inst.scenario
    ids = inst.goal_ids
    locs = inst.world.location_ids
    loc_name = {loc.id: loc.name for loc in s.locations}
    item_of = {g.id: g.item for g in s.goals}
    item_name = {it.id: it.name for it in s.items}
    steps: list[dict[str, Any]] = []
    load = int(inst.in_payload.sum())
    t_prev = np.full(inst.n_samples, inst.start_time)

    def step(kind: str, g: int, loc: int, start: np.ndarray, end: np.ndarray, **extra: Any) -> None:
        s10, s50, s90 = _pct(start)
        p10, p50, p90 = _pct(end)
        item = item_of[ids[g]]
        steps.append({"kind": kind, "goal": ids[g], "item": item, "item_name": item_name[item],
                      "location": locs[loc], "location_name": loc_name[locs[loc]],
                      "s_p10": s10, "s_p50": s50, "s_p90": s90,
                      "t_p10": p10, "t_p50": p50, "t_p90": p90, "load": load, **extra})

    for k, (kind, g) in enumerate(coded):
        a, b = tr.loc_before[k], tr.loc_after[k]
        if a != b:
            step("move", g, b, t_prev, tr.t_move_end[k], **{
                "from": locs[a], "to": locs[b],
                "from_name": loc_name[locs[a]], "to_name": loc_name[locs[b]],
                "distance_m": float(inst.world.dist[a, b]),
                "path": [list(p) for p in inst.world.paths.path_xy(a, b)],
            })
        waited = tr.t_ready[k] - tr.t_move_end[k]
        share = float(np.count_nonzero(waited > EPS)) / inst.n_samples
        if share > 0:
            step("wait", g, b, tr.t_move_end[k], tr.t_ready[k], share_waiting=share,
                 wait_s_p50=float(np.percentile(waited, 50)))
        load = tr.load_after[k]
        extra: dict[str, Any] = {}
        if kind == 1:
            extra["success"] = float(np.count_nonzero(tr.t_end[k] <= inst.t_max[g]) / inst.n_samples)
            extra["t_min"] = float(inst.t_min[g])
            extra["t_max"] = float(inst.t_max[g])
        step(PICK if kind == 0 else PLACE, g, b, tr.t_ready[k], tr.t_end[k], **extra)
        t_prev = tr.t_end[k]
    return steps


def is_close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)


# ---------------------------------------------------------------------------
# Plan comparison (the review's alternatives, the sensitivity table, the
# refinement loop's "what changed")


def _shown(x: float, digits: int = 2) -> str:
    return f"{x:.{digits}f}"


@dataclass
class PlanDiff:
    """What changes from plan ``a`` to plan ``b``."""

    cost_change: float
    human_cost_change: float
    robot_cost_change: float
    order_moves: list[dict[str, Any]] = field(default_factory=list)  # goal, from, to (1-based)
    robot_takes: list[str] = field(default_factory=list)  # skipped in a, attempted in b
    person_takes: list[str] = field(default_factory=list)  # attempted in a, skipped in b
    success_changes: list[dict[str, Any]] = field(default_factory=list)  # goal, before, after
    cost_tol: float = 1e-9  # cost changes up to this are rounding (relative to the costs)

    @property
    def same(self) -> bool:
        return not (self.order_moves or self.robot_takes or self.person_takes
                    or self.success_changes) and abs(self.cost_change) <= self.cost_tol

    def to_dict(self) -> dict[str, Any]:
        return {"cost_change": self.cost_change, "human_cost_change": self.human_cost_change,
                "robot_cost_change": self.robot_cost_change, "order_moves": self.order_moves,
                "robot_takes": self.robot_takes, "person_takes": self.person_takes,
                "success_changes": self.success_changes, "same": self.same}

    def lines(self) -> list[str]:
        """The difference in words, one change a line; a change whose two
        numbers print the same is left out."""
        out = []
        for g in self.robot_takes:
            out.append(f"robot now does {g}")
        for g in self.person_takes:
            out.append(f"{g} goes to the person")
        for m in self.order_moves:
            out.append(f"{m['goal']} moves from position {m['from']} to {m['to']}")
        for c in self.success_changes:
            before, after = _shown(c["before"]), _shown(c["after"])
            if before != after:
                out.append(f"success of {c['goal']}: {before} -> {after}")
        parts = [f"{name} {v:+.1f}" for name, v in (("human", self.human_cost_change),
                                                   ("robot", self.robot_cost_change))
                 if f"{abs(v):.1f}" != "0.0"]
        total = "unchanged" if f"{abs(self.cost_change):.1f}" == "0.0" else f"{self.cost_change:+.1f}"
        out.append(f"cost {total}" + (f" ({', '.join(parts)})" if parts else ""))
        return out


def compare(a: Evaluation, b: Evaluation, goal_ids: Optional[Sequence[str]] = None) -> PlanDiff:
    """How plan ``b`` differs from plan ``a`` (success changes of at least
    half a percentage point)."""
    ids = list(goal_ids) if goal_ids is not None else list(dict.fromkeys(
        list(a.success) + list(b.success)))
    pa = {g: k for k, g in enumerate(a.attempted)}
    pb = {g: k for k, g in enumerate(b.attempted)}
    moves = [{"goal": g, "from": pa[g] + 1, "to": pb[g] + 1}
             for g in a.attempted if g in pb and pa[g] != pb[g]]
    changes = []
    for g in ids:
        before, after = a.success.get(g, 0.0), b.success.get(g, 0.0)
        if abs(after - before) >= SUCCESS_TOL:
            changes.append({"goal": g, "before": before, "after": after, "change": after - before})
    return PlanDiff(
        cost_tol=1e-9 * max(1.0, abs(a.cost), abs(b.cost)),
        cost_change=b.cost - a.cost,
        human_cost_change=b.human_cost - a.human_cost,
        robot_cost_change=b.robot_cost - a.robot_cost,
        order_moves=moves,
        robot_takes=[g for g in b.attempted if g not in pa],
        person_takes=[g for g in a.attempted if g not in pb],
        success_changes=changes,
    )
