"""The one place that converts between stored rows and planner objects.

* a stored scenario (a JSON dict) <-> a planner ``Scenario`` (validated by
  ``parse_scenario``, dumped back as plain JSON);
* the planning ``Instance`` of a revision: revision 0's world samples for
  every revision of a session (common random numbers, as ``fetchwise
  refine``), the revision's own goals and constraints;
* a planner ``Review`` -> the rows stored for it: the review document (the
  keys of ``fetchwise review --json`` plus ``revision``), the dispatch
  document of each diverse plan, one ``PlanRow`` per diverse plan and one
  ``SensitivityRowDB`` per sensitivity row;
* the rows of a planned revision copied to another revision of the same
  scenario (reuse: undo costs nothing).
"""

from __future__ import annotations

import copy
from datetime import datetime
from typing import Any, Optional

from planner.cli import json_safe, tool_version
from planner.dispatch import dispatch_document
from planner.loop import scenario_key
from planner.plan import Instance
from planner.review import Review
from planner.scenario import Scenario, parse_scenario

from .db import rfc3339
from .sessions.models import PlanRow, ReviewDoc, SensitivityRowDB


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """A stored scenario as the planner's model (ScenarioError if invalid)."""
    return parse_scenario(data)


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The scenario as plain JSON, as stored."""
    return json_safe(scenario.model_dump(mode="json"))


def scenario_hash(scenario: Scenario) -> str:
    """The reuse key of a revision (planner.loop.scenario_key)."""
    return scenario_key(scenario)


def revision_instance(session_scenario: dict[str, Any],
                      revision_scenario: dict[str, Any]) -> Instance:
    """The instance a revision is planned on: the samples of the session's
    scenario (revision 0), the revision's goals and constraints."""
    base = Instance.build(scenario_from_dict(session_scenario))
    if revision_scenario == session_scenario:
        return base
    return base.with_scenario(scenario_from_dict(revision_scenario))


def review_rows(rv: Review, inst: Instance, *, revision_id: int, revision_number: int,
                planned_at: datetime, scenario_hash: str,
                version: Optional[str] = None
                ) -> tuple[ReviewDoc, list[PlanRow], list[SensitivityRowDB]]:
    """The rows that store a review (not added to any session)."""
    version = version or tool_version()
    created_at = rfc3339(planned_at)
    document = json_safe({**rv.to_dict(), "revision": revision_number})
    dispatches = [json_safe(dispatch_document(inst, p, created_at=created_at, version=version,
                                              revision=revision_number, choice=k,
                                              steps=steps))
                  for k, (p, steps) in enumerate(zip(rv.diverse, rv.task_plans), 1)]
    doc = ReviewDoc(revision_id=revision_id, status=rv.result.status.value, document=document,
                    dispatches=dispatches, scenario_hash=scenario_hash, created_at=planned_at)
    plans = [PlanRow(revision_id=revision_id, k=k, cost=float(p.cost),
                     human_cost=float(p.human_cost), robot_cost=float(p.robot_cost),
                     attempted=list(p.attempted), skipped=list(p.skipped),
                     actions=[list(a) for a in p.actions],
                     success=json_safe(dict(p.success)))
             for k, p in enumerate(rv.diverse, 1)]
    sens = []
    if rv.sensitivity is not None:
        for r in rv.sensitivity.rows:
            sens.append(SensitivityRowDB(
                revision_id=revision_id, goal=r.goal, relaxed_t_max=float(r.relaxed_t_max),
                cost=json_safe(r.cost), reduction_pct=json_safe(r.reduction_pct),
                plan_changed=bool(r.plan_changed), status=r.status, proven=bool(r.proven)))
    return doc, plans, sens


def copy_rows(doc: ReviewDoc, plans: list[PlanRow], sens: list[SensitivityRowDB], *,
              revision_id: int, revision_number: int
              ) -> tuple[ReviewDoc, list[PlanRow], list[SensitivityRowDB]]:
    """The stored result of one revision for another revision with the same
    scenario: the same plans, costs and rows, under the new revision's
    number (the review's and the dispatch documents' ``revision``)."""
    document = copy.deepcopy(doc.document)
    document["revision"] = revision_number
    dispatches = copy.deepcopy(doc.dispatches or [])
    for d in dispatches:
        d.setdefault("source", {})["revision"] = revision_number
    new_doc = ReviewDoc(revision_id=revision_id, status=doc.status, document=document,
                        dispatches=dispatches, scenario_hash=doc.scenario_hash,
                        created_at=doc.created_at)
    new_plans = [PlanRow(revision_id=revision_id, k=p.k, cost=p.cost, human_cost=p.human_cost,
                         robot_cost=p.robot_cost, attempted=list(p.attempted),
                         skipped=list(p.skipped), actions=copy.deepcopy(p.actions),
                         success=dict(p.success)) for p in plans]
    new_sens = [SensitivityRowDB(revision_id=revision_id, goal=r.goal,
                                 relaxed_t_max=r.relaxed_t_max, cost=r.cost,
                                 reduction_pct=r.reduction_pct, plan_changed=r.plan_changed,
                                 status=r.status, proven=r.proven) for r in sens]
    return new_doc, new_plans, new_sens


def session_status_for(review_status: str, has_plan: bool) -> str:
    """The session's status once its current revision is planned: ready when
    there is a plan to approve (a cancelled or cut-short review keeps its best
    plan so far), infeasible when no plan meets the constraints, failed when
    the search stopped before finding any plan."""
    if has_plan:
        return "ready"
    return "infeasible" if review_status == "infeasible" else "failed"
