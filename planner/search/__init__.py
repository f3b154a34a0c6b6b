"""Exact anytime search for the least-cost feasible plan on the samples."""

from __future__ import annotations

import math
import multiprocessing
import os
from dataclasses import replace
from typing import Optional, Sequence

import numpy as np

from ..plan import EPS, Action, Instance, evaluate
from ..scenario import MAX_DEADLINE_S, Scenario
from .bnb import MAX_OPEN_BYTES, BranchAndBound, greedy_plan, success_limits
from .stop import (
    AnyOf,
    Callbacks,
    Cancelled,
    Clock,
    FunctionCallbacks,
    Infeasibility,
    MaxNodes,
    MaxRuntime,
    PhaseCallbacks,
    Progress,
    SolveResult,
    Status,
    StoppingCriterion,
)

__all__ = [
    "AnyOf", "Callbacks", "Cancelled", "FunctionCallbacks", "Infeasibility", "MaxNodes",
    "MaxRuntime", "PhaseCallbacks", "Progress", "SolveResult", "Status", "StoppingCriterion", "solve",
    "explain_infeasibility", "usable_cpus",
]


def usable_cpus() -> int:
    """The CPUs this process may run on: its affinity mask (``taskset``,
    cpusets), capped by a CPU quota of its control group (``docker run
    --cpus``, compose's ``cpus:``, a Kubernetes limit; a quota of 1.5 CPUs
    counts as 2), at least 1.  ``os.cpu_count()`` is the host's, which in a
    container of two CPUs on a large host would size every pool for the
    host."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        n = os.cpu_count() or 1
    quota = cgroup_cpu_quota()
    if quota is not None:
        n = min(n, math.ceil(quota - 1e-9))
    return max(1, n)


def cgroup_cpu_quota(root: str = "/sys/fs/cgroup",
                     self_cgroup: str = "/proc/self/cgroup") -> Optional[float]:
    """The CPU quota of this process's control group in CPUs (quota over
    period; the least along its path to the root), or None when there is
    none or it cannot be read.  cgroup v2 (``cpu.max``: ``max 100000`` or
    ``200000 100000``) and v1 (``cpu.cfs_quota_us``, -1 for none, over
    ``cpu.cfs_period_us``)."""
    try:
        with open(self_cgroup) as f:
            lines = f.read().splitlines()
    except OSError:
        lines = []
    v2, v1 = None, None
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        if parts[0] == "0" and parts[1] == "":
            v2 = parts[2]
        elif "cpu" in parts[1].split(","):
            v1 = parts[2]
    best: Optional[float] = None

    def take(q: Optional[float]) -> None:
        nonlocal best
        if q is not None and q > 0 and (best is None or q < best):
            best = q

    def read(path: str) -> Optional[str]:
        try:
            with open(path) as f:
                return f.read().strip()
        except OSError:
            return None

    def dirs(base: str, rel: Optional[str]) -> list[str]:
        # the group's directory and each parent up to the mount (in a
        # container the mount is the container's own group: rel is "/")
        rel = (rel or "/").strip("/")
        parts = rel.split("/") if rel else []
        return [os.path.join(base, *parts[:k]) for k in range(len(parts), -1, -1)]

    for d in dirs(root, v2):
        text = read(os.path.join(d, "cpu.max"))
        if text:
            f = text.split()
            if len(f) == 2 and f[0] != "max":
                try:
                    take(int(f[0]) / int(f[1]))
                except (ValueError, ZeroDivisionError):
                    pass
    for base in (os.path.join(root, "cpu,cpuacct"), os.path.join(root, "cpu")):
        for d in dirs(base, v1):
            q, per = read(os.path.join(d, "cpu.cfs_quota_us")), read(os.path.join(d, "cpu.cfs_period_us"))
            try:
                if q is not None and per is not None and int(q) > 0:
                    take(int(q) / int(per))
            except (ValueError, ZeroDivisionError):
                pass
        if os.path.isdir(base):
            break  # cpu and cpu,cpuacct are often the same mount
    return best


def solve(problem: Instance | Scenario, *, time_limit: Optional[float] = None,
          node_limit: Optional[int] = None, stop: Optional[StoppingCriterion] = None,
          callbacks: Optional[Callbacks] = None, collect_band: bool = False,
          explain: bool = True, incumbents: Sequence[Sequence[Action]] = (),
          local_search: Optional[bool] = None,
          max_open_bytes: int = MAX_OPEN_BYTES,
          workers: Optional[int] = None, partner: Optional[bool] = None) -> SolveResult:
    """The exact optimum of the sampled problem (or the best plan found when a
    limit stops the search, with its proven lower bound and gap).

    With ``collect_band`` every feasible plan within the scenario's
    ``diversity.band`` of the optimum is kept (one per attempted order, the
    cheapest action plan each, up to ``band_limit``) in ``result.band``.
    ``incumbents`` are plans (action lists) known or hoped to be feasible:
    each valid one is offered before the search starts, so the answer is
    never worse than the best of them, whatever stops the search.
    An infeasible result is explained within what is left of the time limit
    (and stops on the same cancellation), reporting progress as phase
    ``explain``.

    ``local_search`` (None: when the instance has at least
    ``LOCAL_MIN_GOALS`` goals): the branch and bound runs alone for a probe
    of :func:`local_probe` seconds (at most a tenth of the time limit); when that does
    not finish it, the iterated local search of ``planner.search.local``
    runs in an interlude for :func:`local_budget` seconds from the greedy
    plan (each improvement goes to the callbacks, phase ``search``, with the
    branch and bound's node count and bound at the interlude), its plan
    becomes the incumbent, and the branch and bound goes on with its open
    list for what is left of the limits: the answer is never worse than the
    local search's, and only the branch and bound proves.

    ``workers`` (None: :func:`usable_cpus`): with two or more, the local
    search needs no interlude: from ``LOCAL_MIN_GOALS`` to
    ``LOCAL_BIG_GOALS`` goals it runs in a forked process (see
    ``local.Helper``) beside the branch and bound, from
    ``LOCAL_BESIDE_AFTER_S`` until the branch and bound ends (or it
    stagnates), and its plans are offered and reported as they come; from
    ``LOCAL_BIG_GOALS`` goals a second local search (the next seed) runs
    beside the interlude's.

    ``partner`` (None or True: with two or more workers; False: never): the branch
    and bound forks a partner that searches every other open node by bound
    (``partner.Partner``, ``BranchAndBound.solve``'s split) once the second
    core is free: from ``SPLIT_AFTER_S`` on, once the local search beside
    it is over, or after the interlude.  Never with a ``node_limit``."""
    inst = problem if isinstance(problem, Instance) else Instance.build(problem)
    clock = Clock()
    crit = [c for c in (stop,
                        MaxRuntime(time_limit) if time_limit is not None else None,
                        MaxNodes(node_limit) if node_limit is not None else None) if c is not None]
    criterion = None if not crit else (crit[0] if len(crit) == 1 else AnyOf(*crit))
    div = inst.scenario.diversity
    bnb = BranchAndBound(inst, max_open_bytes=max_open_bytes)  # memory guard (stopped_by "memory")
    index = {gid: k for k, gid in enumerate(inst.goal_ids)}
    seeds = [[(0 if kind == "pick" else 1, index[g]) for kind, g in acts]
             for acts in incumbents if all(g in index for _, g in acts)]
    greedy = greedy_plan(inst)
    if local_search is None:
        local_search = inst.n_goals >= LOCAL_MIN_GOALS
    cb, interlude, beside, split = callbacks, None, None, None
    second = False  # a second core to run a local search or the partner on
    if local_search or partner is not False:
        cores = workers if workers is not None else usable_cpus()
        # (a daemonic process, e.g. a pool's worker, may have no children)
        second = cores >= 2 and not multiprocessing.current_process().daemon
    if local_search:
        if second and inst.n_goals < LOCAL_BIG_GOALS:
            beside = _Beside(inst, greedy, time_limit, clock)
            split = beside.split
        else:
            # the local search reports its plans itself, and they come back
            # from the branch and bound when offered: reported once
            cb = _Once(callbacks) if callbacks is not None else None
            interlude = _interlude(inst, greedy, time_limit, stop, cb, clock, second)
    if partner is False:
        split = None
    elif second and split is None:
        split = _split_after
    try:
        result = bnb.solve(stop=criterion, callbacks=cb, band=div.band, band_limit=div.band_limit,
                           collect_band=collect_band, incumbent_actions=greedy,
                           incumbents=seeds, interlude=interlude, beside=beside, split=split,
                           clock=clock)
    finally:
        if beside is not None:
            beside.close()
    if result.status == Status.INFEASIBLE and explain:
        budget = None if time_limit is None else max(0.05, time_limit - clock.elapsed())
        result.infeasibility = explain_infeasibility(
            inst, time_limit=budget, stop=stop,
            callbacks=PhaseCallbacks(callbacks, "explain", clock=clock) if callbacks else None)
    return result


LOCAL_MIN_GOALS = 9  # local search by default from this many goals (smaller: the B&B alone)
LOCAL_SHARE = 0.1  # share of the time limit given to the local search
LOCAL_MAX_S = 3.0  # at most this long
LOCAL_NO_LIMIT_S = 1.0  # without a time limit
# from this many goals the branch and bound seldom proves anything in its
# probe, and the local search needs longer (20 goals, from the greedy plan:
# within 1 % of the best known plan after 0.4-4.0 s of solve() on five of six
# rows, 11 s on the sixth): a short probe, a longer local search
LOCAL_BIG_GOALS = 16
LOCAL_BIG_PROBE_S = 0.1
LOCAL_BIG_MAX_S = 8.0


def local_budget(inst: Instance, time_limit: Optional[float]) -> float:
    """Seconds of local search between the probe and the branch and bound."""
    if time_limit is None:
        return LOCAL_NO_LIMIT_S
    cap = LOCAL_BIG_MAX_S if inst.n_goals >= LOCAL_BIG_GOALS else LOCAL_MAX_S
    return min(LOCAL_SHARE * time_limit, cap)


def local_probe(inst: Instance, time_limit: Optional[float]) -> float:
    """Seconds of branch and bound before the local search's interlude."""
    probe = LOCAL_BIG_PROBE_S if inst.n_goals >= LOCAL_BIG_GOALS else LOCAL_PROBE_S
    return probe if time_limit is None else min(probe, LOCAL_SHARE * time_limit)


def local_stagnation(inst: Instance) -> int:
    """Rounds without improvement after which the local search stops early."""
    return max(30, 5 * inst.n_goals)


LOCAL_PROBE_S = 1.0  # the branch and bound alone first, for at most this long


class _Once(Callbacks):
    """Forwards the reports of the branch and bound and of the local search
    run in its interlude: incumbents only when they improve on those already
    reported (a local-search plan comes back from the search when offered)."""

    def __init__(self, inner: Callbacks):
        self.inner, self.best = inner, np.inf

    def on_progress(self, progress: Progress) -> None:
        self.inner.on_progress(progress)

    def on_incumbent(self, cost: float, progress: Progress) -> None:
        if cost < self.best - 1e-12:
            self.best = cost
            self.inner.on_incumbent(cost, progress)


def _interlude(inst: Instance, greedy, time_limit, stop, cb, clock, helper: bool) -> tuple:
    """The branch and bound's interlude, after a short probe (most instances
    of up to a dozen goals are proven in it): the local search runs
    ``local_budget`` seconds from the greedy plan (with its helper beside it
    when ``helper``), every plan it finds is offered to the branch and bound
    as an incumbent, and the branch and bound goes on with its open list
    (nothing is searched twice)."""

    def fn(at: Progress) -> list:
        return _run_local_search(inst, greedy, time_limit, stop, cb, clock, at, helper)

    return local_probe(inst, time_limit), fn


LOCAL_BESIDE_AFTER_S = 0.25  # the local search beside the branch and bound starts after this
LOCAL_BESIDE_STAGNATION = 1  # it stops after this many times the interlude's rounds without gain
SPLIT_AFTER_S = 0.5  # the branch and bound forks its partner (see bnb.solve's split) from this


def _split_after(elapsed: float) -> Optional[list]:
    """Without a local search beside it (none, or the interlude's, which
    is over when this is asked): the partner from ``SPLIT_AFTER_S`` on."""
    return [] if elapsed >= SPLIT_AFTER_S else None


class _Beside:
    """The local search in a forked process beside the branch and bound
    (``local.Helper``, the seed the interlude's would have), its ``beside``:
    started at the first call from ``LOCAL_BESIDE_AFTER_S`` on (most
    instances of up to a dozen goals are proven before), it runs until the
    branch and bound ends, what is left of the time limit, or
    ``LOCAL_BESIDE_STAGNATION`` times the interlude's rounds without gain.
    Each call returns the plans it improved to since the last, which the
    branch and bound offers as incumbents (and so reports); the last call
    stops it and returns what it sent until then.  Unlike the interlude,
    the branch and bound never waits, and the local search may run longer
    (its stagnation is what frees the second core: on a shared host two
    busy processes slow each other).  Where no process can be had, the
    branch and bound goes on alone."""

    def __init__(self, inst: Instance, greedy, time_limit: Optional[float], clock: Clock):
        from . import local  # (imported when used, as the interlude does)

        self.local = local
        self.inst, self.greedy, self.time_limit, self.clock = inst, greedy, time_limit, clock
        self.helper = None
        self.failed = False  # no process could be had

    def __call__(self, elapsed: float, last: bool) -> list:
        h = self.helper
        if last:
            self.helper = None
            return [] if h is None else [actions for _, actions in h.close()]
        if h is None:
            if self.failed or elapsed < LOCAL_BESIDE_AFTER_S:
                return []
            left = None if self.time_limit is None else self.time_limit - self.clock.elapsed()
            if left is not None and left <= 0:
                return []
            try:
                h = self.helper = self.local.Helper(
                    self.inst, [self.greedy], seed=self.local.LocalSearch.default_seed(self.inst),
                    time_limit=left, stagnation=LOCAL_BESIDE_STAGNATION * local_stagnation(self.inst))
            except OSError:  # no process to be had (a limit on processes): the B&B alone
                self.failed = True
                return []
        return [actions for _, actions in h.poll()]

    def split(self, elapsed: float) -> Optional[list]:
        """The branch and bound's ``split``: the second core is its
        partner's from ``SPLIT_AFTER_S`` on, once the local search is over
        (it stagnated, or could not start); docs/model.md, section 6, says
        what ending it sooner or later measured."""
        if elapsed < SPLIT_AFTER_S:
            return None
        h = self.helper
        if h is None:
            return [] if self.failed or elapsed >= LOCAL_BESIDE_AFTER_S else None
        if not h.done:
            return None
        self.helper = None
        return [actions for _, actions in h.close()]

    def close(self) -> None:
        """End it if the last call did not (the caller's, e.g. on an exception)."""
        h, self.helper = self.helper, None
        if h is not None:
            h.close()


def _run_local_search(inst: Instance, greedy, time_limit, stop, callbacks: Optional[Callbacks],
                      clock: Clock, at: Progress, helper: bool = False) -> list:
    """The local search of the interlude, and its helper's beside it when
    ``helper``; the plans they found.  Their reports carry the branch and
    bound's node count and bound at the interlude (``at``)."""
    from .local import Helper, LocalSearch

    best = [np.inf]  # the least cost found by either search, for the reports

    def progress(cost: Optional[float]) -> Progress:
        if at.incumbent is not None and (cost is None or cost > at.incumbent):
            cost = at.incumbent
        if cost is None or best[0] < cost:
            cost = None if not np.isfinite(best[0]) else best[0]
        return replace(at, elapsed_s=clock.elapsed(), incumbent=cost,
                       lower_bound=at.lower_bound if cost is None else min(at.lower_bound, cost))

    def found(cost: float) -> None:
        if cost < best[0]:
            best[0] = cost
            if callbacks is not None:
                pr = progress(cost)
                callbacks.on_incumbent(float(cost), pr)
                callbacks.on_progress(pr)

    last = [clock.elapsed()]

    def on_progress(cost: Optional[float], elapsed: float) -> None:
        if side is not None:
            sent = side.poll()
            if sent:
                found(min(c for c, _ in sent))
        if callbacks is not None and (side is None or elapsed - last[0] >= REPORT_LOCAL_S):
            last[0] = elapsed
            callbacks.on_progress(progress(cost))

    ls = LocalSearch(inst)
    budget = local_budget(inst, time_limit)
    side = None
    try:
        if helper:
            try:
                side = Helper(inst, [greedy], seed=ls.seed + 1, time_limit=budget,
                              stagnation=local_stagnation(inst))
            except OSError:  # no process to be had (a limit on processes): one search
                side = None
        # from the greedy plan only: started from the probe's plan (better at
        # first) the descent ends in a worse basin (normal-20-0: +32 % at 20 s
        # against +0 % from the greedy plan); the probe's plan stays the B&B's
        res = ls.run([greedy], time_limit=budget, stop=stop, stagnation=local_stagnation(inst),
                     on_improve=lambda cost, actions, elapsed: found(cost),
                     on_progress=on_progress, clock=clock,
                     progress_every=POLL_HELPER_S if side is not None else REPORT_LOCAL_S)
    finally:
        if side is not None:
            side.close()  # what it sent last is in side.best, reported below
    plans = [] if res.actions is None else [res.actions]
    if side is not None and side.best is not None:
        found(side.best[0])
        plans.append(side.best[1])
    return plans


REPORT_LOCAL_S = 0.25  # the local search's progress reports
POLL_HELPER_S = 0.02  # how often the helper's plans are read meanwhile


class _FirstFeasible:
    def __call__(self, progress: Progress) -> bool:
        return progress.incumbent is not None


def feasible(inst: Instance, scenario: Scenario, *, stop: Optional[StoppingCriterion] = None,
             callbacks: Optional[Callbacks] = None) -> Optional[bool]:
    """Has ``scenario`` (a variant of the instance's, on the same samples) a
    feasible plan?  None: stopped before knowing."""
    variant = inst.with_scenario(scenario)
    first = _FirstFeasible()
    r = BranchAndBound(variant).solve(stop=AnyOf(first, stop) if stop is not None else first,
                                      callbacks=callbacks,
                                      incumbent_actions=greedy_plan(variant))
    if r.best is not None:
        return True
    return False if r.status == Status.INFEASIBLE else None


def _feasible(inst: Instance, must: set[int], floors: dict[int, float],
              stop: Optional[StoppingCriterion],
              callbacks: Optional[Callbacks] = None) -> Optional[bool]:
    """Is there a plan meeting these constraints? None: stopped before knowing."""
    s = inst.scenario
    goals = []
    for k, g in enumerate(s.goals):
        if k in floors or inst.must_attempt[k] or inst.in_payload[k]:
            goals.append(g.model_copy(update={"min_success": floors.get(k, 0.0)}))
        else:
            goals.append(g)
    cons = s.constraints.model_copy(update={
        "must_attempt": tuple(inst.goal_ids[k] for k in sorted(must))})
    return feasible(inst, s.model_copy(update={"goals": tuple(goals), "constraints": cons}),
                    stop=stop, callbacks=callbacks)


def best_success_bounds(inst: Instance, goals: list[int]) -> list[float]:
    """For each goal, the share of samples in which it could succeed at all:
    the robot going for it straight from the start along the fastest chain of
    legs of each sample with its stops' times (``leg_bounds``: an upper bound
    for any plan)."""
    if not goals:
        return []
    Q = success_limits(inst)[inst.start]  # the search's success limits
    t0 = np.full(inst.n_samples, inst.start_time)
    rows = [g if inst.in_payload[g] else inst.n_goals + g for g in goals]
    return (np.count_nonzero(t0 <= Q[rows], axis=1) / inst.n_samples).tolist()


def best_success_first(inst: Instance, g: int) -> float:
    """Best success of goal g if the robot did it first (after delivering a
    payload item when its hands are full): a success some plan reaches."""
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


def explain_infeasibility(inst: Instance, *, time_limit: Optional[float] = None,
                          stop: Optional[StoppingCriterion] = None,
                          callbacks: Optional[Callbacks] = None) -> Infeasibility:
    """Which constraints cannot hold together (a deletion filter over the
    must-attempt and minimum-success constraints yields an irreducible set),
    with the best success reachable for each goal concerned, and the single
    inputs that would make the problem feasible.  Given a time limit or a
    stop, a constraint whose test is cut short is kept, and the explanation
    says it may not be minimal.  Every test reports its progress to
    ``callbacks`` (at least twice a second)."""
    ids = inst.goal_ids
    clock = Clock()
    required = [k for k in range(inst.n_goals) if inst.must_attempt[k] or inst.in_payload[k]]
    atoms: list[tuple[str, int]] = [("must_attempt", k) for k in required if inst.must_attempt[k]]
    atoms += [("min_success", k) for k in required if inst.min_success[k] > EPS]
    minimal = True

    def criterion() -> Optional[StoppingCriterion]:
        crit = [c for c in (stop, MaxRuntime(max(0.01, time_limit - clock.elapsed()))
                            if time_limit is not None else None) if c is not None]
        return AnyOf(*crit) if crit else None

    def holds(kept: list[tuple[str, int]]) -> Optional[bool]:
        must = {k for kind, k in kept if kind == "must_attempt"}
        floors = {k: float(inst.min_success[k]) for kind, k in kept if kind == "min_success"}
        return _feasible(inst, must, floors, criterion(), callbacks)

    kept = list(atoms)
    for a in list(atoms):
        trial = [x for x in kept if x != a]
        answer = holds(trial)
        if answer is None:
            minimal = False  # not known: keep the constraint
        elif not answer:
            kept = trial
    goals = sorted({k for _, k in kept})
    described = []
    for kind, k in kept:
        if kind == "must_attempt":
            described.append(f"must_attempt {ids[k]}")
        else:
            described.append(f"min_success {ids[k]} >= {inst.min_success[k]:.2f}")
    for k in required:
        if inst.in_payload[k] and k in goals:
            described.append(f"{ids[k]} is on the robot and must be delivered")
    best = dict(zip((ids[k] for k in goals), best_success_bounds(inst, goals)))
    first = {ids[k]: best_success_first(inst, k) for k in goals}
    parts = [f"{ids[k]} at most {best[ids[k]]:.2f} ({first[ids[k]]:.2f} doing it first)"
             for k in goals]
    if len(kept) == 1 and kept[0][0] == "min_success":
        k = kept[0][1]
        msg = (f"{ids[k]} cannot reach its minimum success {inst.min_success[k]:.2f}: "
               f"at most {best[ids[k]]:.2f} is possible ({first[ids[k]]:.2f} doing it first)")
    else:
        msg = ("these constraints cannot hold together: " + "; ".join(described)
               + ". Best success possible for each: " + ", ".join(parts))
    suggestions, complete = single_input_fixes(inst, kept, best, stop=criterion,
                                               callbacks=callbacks)
    if not minimal:
        msg += " (the time limit cut the analysis short: the list may hold more than needed)"
    elif not complete:
        msg += " (the time limit cut the search for single inputs that help short)"
    minimal = minimal and complete
    return Infeasibility(message=msg, constraints=described, best_success=best,
                         goals=[ids[k] for k in goals], first_success=first, minimal=minimal,
                         suggestions=suggestions)


def single_input_fixes(inst: Instance, kept: list[tuple[str, int]], best: dict[str, float], *,
                       stop, callbacks: Optional[Callbacks] = None) -> tuple[list[dict], bool]:
    """For the goals of an irreducible set, the single inputs (paper Table I)
    that make the whole problem feasible, each tested by a search: let the
    person take a required goal (x3), lower a minimum success to the highest
    value that works (x4, found by bisection over the shares k/N; rounded
    down to two decimals), or relax a deadline by ``sensitivity.relax_s``
    (x1).  ``stop`` is called for a fresh stopping criterion per test.
    Returns the inputs and whether every test ran to its answer (false: a
    limit cut one short, so the list may miss some or a minimum be low)."""
    s = inst.scenario
    ids = inst.goal_ids
    N = inst.n_samples
    out: list[dict] = []
    cons = s.constraints

    complete = True

    def works(scenario: Scenario) -> bool:
        nonlocal complete
        answer = feasible(inst, scenario, stop=stop(), callbacks=callbacks)
        complete = complete and answer is not None
        return answer is True

    def with_goal(k: int, **update) -> Scenario:
        goals = tuple(g.model_copy(update=update) if j == k else g for j, g in enumerate(s.goals))
        return s.model_copy(update={"goals": goals})

    for k in sorted({k for _, k in kept}):
        gid = ids[k]
        if any(kind == "min_success" and j == k for kind, j in kept):
            if works(with_goal(k, min_success=0.0)):
                lo, hi = 0, int(np.floor(best.get(gid, 1.0) * N + 1e-9))  # lo works
                while lo < hi:
                    mid = (lo + hi + 1) // 2
                    if works(with_goal(k, min_success=mid / N)):
                        lo = mid
                    else:
                        hi = mid - 1
                value = np.floor(lo / N * 100 + 1e-9) / 100
                # a minimum of 0 would let the robot attempt it and always be late: no fix
                if 0.01 - 1e-9 <= value < inst.min_success[k] - 1e-9:
                    out.append({"inputs": [{"kind": "x4", "goal": gid, "min_success": float(value)}],
                                "text": f"lower {gid}'s minimum to {value:.2f}"})
        if inst.must_attempt[k] and not inst.in_payload[k]:
            variant = s.model_copy(update={"constraints": cons.model_copy(update={
                "must_attempt": tuple(g for g in cons.must_attempt if g != gid),
                "must_skip": tuple(cons.must_skip) + (gid,)})})
            if works(variant):
                out.append({"inputs": [{"kind": "x3", "goal": gid}],
                            "text": f"let the person take {gid}"})
        t_max = min(float(inst.t_max[k]) + s.sensitivity.relax_s, MAX_DEADLINE_S)
        if t_max > inst.t_max[k] and works(with_goal(k, t_max=t_max)):
            out.append({"inputs": [{"kind": "x1", "goal": gid, "t_max": t_max}],
                        "text": f"move {gid}'s deadline to {_mmss(t_max)}"})
    return out, complete


def _mmss(seconds: float) -> str:
    m, sec = divmod(int(round(seconds)), 60)
    return f"{m}:{sec:02d}"
