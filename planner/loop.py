"""The refinement loop as one object: revisions, undo, goto, planning each
revision on the same world samples, and the approved document.

``fetchwise refine`` (planner/cli.py) is a text layer over a Refinement, and
the web service rebuilds one from its stored revisions (``replay``) to make
the next revision and to plan and approve; so the two cannot drift.

* Revision 0 is the scenario of ``inst0``; every revision is planned on
  ``inst0``'s world samples (common random numbers: a change of constraints,
  never a change of luck).
* A revision whose scenario equals one already planned reuses that review
  (the same constraints on the same samples give the same plans): undo and
  goto cost nothing.  The reuse key is ``scenario_key``, a sha256 of the
  scenario's canonical JSON, which is also what the service stores.
* A change that is refused raises ScenarioError, its messages in the review
  table's terms, and changes nothing.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any, Mapping, Optional, Sequence, Union

from pydantic import ValidationError

from . import review as review_module
from .dispatch import dispatch_document
from .plan import Instance
from .refine import History, HumanInput, Revision, check_inputs
from .review import Review
from .scenario import Problem, Scenario, ScenarioError
from .search import Status

__all__ = ["Refinement", "scenario_key"]


def scenario_key(scenario: Scenario) -> str:
    """sha256 (hex) of the scenario's canonical JSON (the JSON dump with
    sorted keys and no spaces): equal for equal scenarios, in any process."""
    text = json.dumps(scenario.model_dump(mode="json"), sort_keys=True,
                      separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


InputLike = Union[HumanInput, Mapping[str, Any]]


def _inputs(scenario: Scenario, given: Sequence[InputLike]) -> list[HumanInput]:
    """HumanInputs from HumanInputs or their JSON objects.  A JSON object of
    the right shape whose values are out of range (a deadline before the
    window opens or past the latest allowed, a probability of 2) is made
    unchecked first, so that check_inputs reports it in the table's terms
    (as parse_command does); other shape errors keep pydantic's message
    with the path ``inputs[k].field``."""
    out: list[HumanInput] = []
    problems: list[Problem] = []
    for k, item in enumerate(given):
        if isinstance(item, HumanInput):
            out.append(item)
            continue
        if not isinstance(item, Mapping):
            problems.append(Problem(f"inputs[{k}]", "an input is an object "
                                    '{"kind", "goal", "t_max"?, "min_success"?}'))
            continue
        try:
            out.append(HumanInput.model_validate(dict(item)))
            continue
        except ValidationError as e:
            errors = e.errors()
        # only number ranges wrong: let check_inputs say it in the table's terms
        ranged = all(err.get("type") in ("greater_than_equal", "less_than_equal",
                                         "greater_than", "less_than")
                     and err["loc"] and err["loc"][0] in ("t_max", "min_success")
                     for err in errors)
        if ranged:
            out.append(HumanInput.model_construct(**dict(item)))
            continue
        for err in errors:
            loc = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err["loc"])
            problems.append(Problem(f"inputs[{k}]{loc}", err["msg"]))
    if problems:
        raise ScenarioError(problems)
    problems = check_inputs(scenario, out)
    if problems:
        raise ScenarioError(problems)
    # check_inputs covers HumanInput's ranges; this validation is the last word
    checked = []
    for k, inp in enumerate(out):
        try:
            checked.append(HumanInput(**inp.model_dump(exclude_none=True)))
        except ValidationError as e:
            problems += [Problem(f"inputs[{k}]." + ".".join(map(str, err["loc"])), err["msg"])
                         for err in e.errors()]
    if problems:
        raise ScenarioError(problems)
    return checked


class Refinement:
    """The refinement loop of one person on one scenario (see the module)."""

    def __init__(self, inst0: Instance):
        self.inst0 = inst0
        self.history = History.start(inst0.scenario)
        self._keys: list[str] = [scenario_key(inst0.scenario)]  # per revision
        self._insts: dict[str, Instance] = {self._keys[0]: inst0}
        self._reviews: dict[str, Review] = {}

    @classmethod
    def replay(cls, inst0: Instance, records: Sequence[Mapping[str, Any]]) -> "Refinement":
        """The Refinement of stored revisions, in order: each ``{"number",
        "inputs": [HumanInput dicts], "undo_of", "goto_of"}`` (``Revision.
        to_dict()`` has these keys; a record of revision 0 may lead).  Each
        record is applied as the change it was (undo, goto or its inputs), so
        the history, undo stack included, is the one that made them.  A
        record that does not follow (a wrong number, parent or scenario_hash
        when given) raises ValueError: the stored revisions are not a
        history."""
        loop = cls(inst0)
        for rec in records:
            n = rec.get("number")
            if n == 0:
                if rec.get("inputs") or rec.get("undo_of") is not None \
                        or rec.get("goto_of") is not None:
                    raise ValueError("revision 0 is the scenario as given: no inputs, undo or goto")
                loop._check(rec)
                continue
            expected = len(loop.history.revisions)
            if n != expected:
                raise ValueError(f"stored revision {n} follows revision {expected - 1}: "
                                 f"expected revision {expected}")
            try:
                if rec.get("undo_of") is not None:
                    rev = loop.change(undo=True)
                    if rev.undo_of != rec["undo_of"]:
                        raise ValueError(f"revision {n} undoes revision {rev.undo_of}, "
                                         f"stored as undoing {rec['undo_of']}")
                elif rec.get("goto_of") is not None:
                    loop.change(goto=int(rec["goto_of"]))
                else:
                    loop.change(inputs=list(rec.get("inputs") or []))
            except ScenarioError as e:
                raise ValueError(f"stored revision {n} cannot be replayed: {e}") from None
            loop._check(rec)
        return loop

    def _check(self, rec: Mapping[str, Any]) -> None:
        rev = self.history.revisions[rec["number"]]
        if "parent" in rec and rec["parent"] != rev.parent:
            raise ValueError(f"revision {rev.number} has parent {rev.parent}, "
                             f"stored as {rec['parent']}")
        key = rec.get("scenario_hash")
        if key is not None and key != self._keys[rev.number]:
            raise ValueError(f"revision {rev.number}'s scenario differs from the stored one")

    # -- the revisions

    @property
    def current(self) -> Revision:
        return self.history.current

    def revision(self, n: int) -> Revision:
        """Revision ``n``; ScenarioError naming the revisions there are."""
        last = self.current.number
        if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n <= last:
            raise ScenarioError([Problem("revision", f"there is no revision {n}: the revisions "
                                                     f"are 0 to {last}")])
        return self.history.revisions[n]

    def key(self, n: int) -> str:
        """scenario_key of revision ``n``'s scenario."""
        self.revision(n)
        return self._keys[n]

    def change(self, *, inputs: Optional[Sequence[InputLike]] = None, undo: bool = False,
               goto: Optional[int] = None) -> Revision:
        """The next revision: ``inputs`` applied to the current one (HumanInputs
        or their JSON objects, one batch), ``undo`` (the constraints from
        before the last change still in effect) or ``goto`` N (the
        constraints of revision N); exactly one of them.  A refused change
        raises ScenarioError and changes nothing."""
        given = (inputs is not None) + bool(undo) + (goto is not None)
        if given != 1:
            raise ScenarioError([Problem("change", "give one of: inputs, undo or goto")])
        if undo:
            rev = self.history.undo()
        elif goto is not None:
            if not isinstance(goto, int) or isinstance(goto, bool):
                raise ScenarioError([Problem("goto", f"goto {goto!r}: a revision number, 0 to "
                                                     f"{self.current.number}")])
            rev = self.history.goto(goto)
        else:
            rev = self.history.add(_inputs(self.current.scenario, list(inputs)))
        self._keys.append(scenario_key(rev.scenario))
        return rev

    # -- planning

    def instance(self, n: int) -> Instance:
        """Revision ``n`` on revision 0's world samples."""
        key = self.key(n)
        inst = self._insts.get(key)
        if inst is None:
            inst = self._insts[key] = self.inst0.with_scenario(self.history.revisions[n].scenario)
        return inst

    def planned(self, n: int) -> Optional[Review]:
        """Revision ``n``'s review when its scenario was planned, else None."""
        return self._reviews.get(self.key(n))

    def review(self, n: int, **review_kwargs: Any) -> Review:
        """Revision ``n``'s review (planner.review.review with ``review_kwargs``:
        workers, time_limit, callbacks, stop), planned once per distinct
        scenario and reused after.  A review stopped on request (status
        cancelled) is returned but not kept, so asking again plans again."""
        key = self.key(n)
        rv = self._reviews.get(key)
        if rv is None:
            rv = review_module.review(self.instance(n), **review_kwargs)
            if rv.result.status is not Status.CANCELLED:
                self._reviews[key] = rv
        return rv

    def approved(self, n: int, k: int, *, created_at: str, version: str) -> dict[str, Any]:
        """Plan ``k`` (1-based) of revision ``n``'s review as the approved
        document of ``fetchwise refine``: ``{"revision", "choice", "plan",
        "dispatch", "task_plan"}`` (``task_plan`` is the dispatch's robot
        steps).  The revision must have been planned (``review``).  Does not
        change the history (``history.approved`` is the caller's to set).
        ScenarioError (path ``approve``) when there is no such revision or
        plan, or the revision was not planned or has no feasible plan."""
        last = self.current.number
        if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n <= last:
            raise ScenarioError([Problem("approve", f"there is no revision {n}: the revisions "
                                                    f"are 0 to {last}")])
        rv = self.planned(n)
        if rv is None:
            raise ScenarioError([Problem("approve", f"revision {n} was not planned: "
                                                    "nothing to approve")])
        if rv.best is None or not rv.diverse:
            raise ScenarioError([Problem("approve", f"revision {n} has no feasible plan: "
                                                    "nothing to approve; undo, or give "
                                                    "another input")])
        if not isinstance(k, int) or isinstance(k, bool) or not 1 <= k <= len(rv.diverse):
            raise ScenarioError([Problem("approve", f"there is no Plan {k}: revision {n} shows "
                                                    f"Plan 1 to {len(rv.diverse)}")])
        plan = rv.diverse[k - 1]
        dispatch = dispatch_document(self.instance(n), plan, revision=n, choice=k,
                                     created_at=created_at, version=version,
                                     steps=rv.task_plans[k - 1] if rv.task_plans else None)
        return {"revision": n, "choice": k, "plan": plan.to_dict(), "dispatch": dispatch,
                "task_plan": dispatch["robot"]["steps"]}
