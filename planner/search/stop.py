"""Stopping criteria, progress callbacks and the search result types.

Stopping criteria follow PyVRP's ``pyvrp/stop``: small objects that are asked
"stop now?" with the current progress.  They let a caller combine a time
limit with "cancel requested" without the planner knowing where that request
comes from.  The planner reads no clock except through these criteria.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Callable, Optional, Protocol

if TYPE_CHECKING:  # pragma: no cover
    from ..plan import Evaluation


class Status(str, enum.Enum):
    OPTIMAL = "optimal"  # proven optimal on the samples
    FEASIBLE = "feasible"  # stopped early by a limit, best plan so far
    INFEASIBLE = "infeasible"  # proven: no plan meets the constraints
    CANCELLED = "cancelled"  # stopped on request
    UNKNOWN = "unknown"  # stopped by a limit before any feasible plan was found


@dataclass(frozen=True)
class Progress:
    nodes: int
    elapsed_s: float
    incumbent: Optional[float]  # cost of the best plan so far (None: none yet)
    lower_bound: float
    open_nodes: int
    # what is being solved: "search" (the scenario itself), "band" (its
    # optimum is proven, the near-optimal band is still being filled),
    # "explain" (why no plan exists), "sensitivity" (relaxed deadlines),
    # "counterfactuals" (why goals are skipped); during a review's
    # re-solves, how many of them are done
    phase: str = "search"
    tasks_done: int = 0
    tasks_total: int = 0

    @property
    def gap(self) -> Optional[float]:
        return relative_gap(self.incumbent, self.lower_bound)


def relative_gap(incumbent: Optional[float], lower_bound: float) -> Optional[float]:
    if incumbent is None:
        return None
    if incumbent <= 1e-12:
        return 0.0
    return max(0.0, (incumbent - lower_bound) / incumbent)


class StoppingCriterion(Protocol):
    def __call__(self, progress: Progress) -> bool:  # pragma: no cover - protocol
        ...


class MaxRuntime:
    def __init__(self, seconds: float):
        if seconds <= 0:
            raise ValueError(f"time limit must be positive, got {seconds}")
        self.seconds = seconds

    def __call__(self, progress: Progress) -> bool:
        return progress.elapsed_s >= self.seconds


class MaxNodes:
    def __init__(self, nodes: int):
        if nodes < 1:
            raise ValueError(f"node limit must be at least 1, got {nodes}")
        self.nodes = nodes

    def __call__(self, progress: Progress) -> bool:
        return progress.nodes >= self.nodes


class Cancelled:
    """Stops when ``requested()`` returns true (a threading.Event's is_set,
    a database poll, ...).  The search reports status CANCELLED."""

    def __init__(self, requested: Callable[[], bool]):
        self.requested = requested

    def __call__(self, progress: Progress) -> bool:
        return bool(self.requested())


class AnyOf:
    def __init__(self, *criteria: Optional[StoppingCriterion]):
        self.criteria = [c for c in criteria if c is not None]

    def __call__(self, progress: Progress) -> bool:
        return any(c(progress) for c in self.criteria)

    def cancelled(self, progress: Progress) -> bool:
        """Did a cancellation among the criteria (nested ones too) ask to stop?"""
        return any((isinstance(c, Cancelled) and c(progress))
                   or (isinstance(c, AnyOf) and c.cancelled(progress)) for c in self.criteria)


class Callbacks:
    """No-op base class; override what you need (PyVRP's search callbacks)."""

    def on_progress(self, progress: Progress) -> None:
        pass

    def on_incumbent(self, cost: float, progress: Progress) -> None:
        pass


class FunctionCallbacks(Callbacks):
    def __init__(self, on_progress: Callable[[Progress], None]):
        self._fn = on_progress

    def on_progress(self, progress: Progress) -> None:
        self._fn(progress)


class PhaseCallbacks(Callbacks):
    """Forwards an inner solve's progress under a phase name, with the task
    counts and the elapsed time of the whole job (``clock``).  ``standing``
    (incumbent, lower bound), if given, replaces the inner solve's: a
    review's re-solves report the scenario's own plan and bound, where the
    job stands (a relaxed deadline's cheaper plan is not the revision's),
    with their own node counts."""

    def __init__(self, inner: Optional[Callbacks], phase: str, *, clock: Optional["Clock"] = None,
                 tasks_done: int = 0, tasks_total: int = 0,
                 standing: Optional[tuple[Optional[float], float]] = None):
        self.inner = inner
        self.phase = phase
        self.clock = clock
        self.tasks_done = tasks_done
        self.tasks_total = tasks_total
        self.standing = standing

    def relabel(self, progress: Progress) -> Progress:
        kw = {} if self.standing is None else dict(
            incumbent=self.standing[0], lower_bound=self.standing[1])
        return replace(progress, phase=self.phase, tasks_done=self.tasks_done,
                       tasks_total=self.tasks_total,
                       elapsed_s=self.clock.elapsed() if self.clock else progress.elapsed_s, **kw)

    def on_progress(self, progress: Progress) -> None:
        if self.inner is not None:
            self.inner.on_progress(self.relabel(progress))

    def on_incumbent(self, cost: float, progress: Progress) -> None:
        if self.inner is not None and self.phase in ("search", "band"):
            self.inner.on_incumbent(cost, self.relabel(progress))


class Clock:
    """The only clock the search reads (monotonic)."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()

    def elapsed(self) -> float:
        return time.monotonic() - self.t0


def utc_timestamp() -> str:
    """The wall-clock time now, ISO 8601 in UTC to the second
    (``2025-01-31T14:05:09+00:00``): for a caller to stamp a document (the
    dispatch document's ``created_at``); the search never reads it."""
    return time.strftime("%Y-%m-%dT%H:%M:%S+00:00", time.gmtime())


@dataclass
class Infeasibility:
    """Why no plan meets the constraints."""

    message: str
    constraints: list[str]  # the constraints that cannot hold together
    best_success: dict[str, float]  # goal id -> the most any plan could reach (upper bound)
    goals: list[str] = field(default_factory=list)
    first_success: dict[str, float] = field(default_factory=dict)  # reached doing it first
    minimal: bool = True  # False: a time limit cut the analysis short
    # single inputs that make the problem feasible: {"inputs": [{"kind", "goal",
    # "t_max"? | "min_success"?}], "text": "lower g1's minimum to 0.66"}
    suggestions: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"message": self.message, "constraints": list(self.constraints),
                "goals": list(self.goals), "best_success": dict(self.best_success),
                "first_success": dict(self.first_success), "minimal": self.minimal,
                "suggestions": [dict(s) for s in self.suggestions]}


@dataclass
class SolveResult:
    status: Status
    best: Optional["Evaluation"]
    nodes: int
    elapsed_s: float
    lower_bound: float
    band: list["Evaluation"] = field(default_factory=list)
    infeasibility: Optional[Infeasibility] = None
    first_incumbent_s: Optional[float] = None
    stopped_by: Optional[str] = None  # "limit", "cancelled" or "memory" when stopped early
    band_complete: bool = False  # the band was collected and the search ran to its end
    dominated: int = 0
    pruned: int = 0
    # most bytes the nodes' sample-time vectors held at once (the memory guard's measure)
    peak_time_bytes: int = 0

    @property
    def gap(self) -> Optional[float]:
        return relative_gap(self.best.cost if self.best else None, self.lower_bound)

    def stats(self) -> dict[str, Any]:
        return {"nodes": self.nodes, "elapsed_s": self.elapsed_s,
                "lower_bound": self.lower_bound, "gap": self.gap,
                "first_incumbent_s": self.first_incumbent_s, "stopped_by": self.stopped_by,
                "band_complete": self.band_complete,
                "pruned": self.pruned, "dominated": self.dominated}
