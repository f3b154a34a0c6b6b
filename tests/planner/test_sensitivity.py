"""Deadline sensitivity and skipped-goal counterfactuals (section 8)."""

from __future__ import annotations

import pytest

from planner.plan import Instance
from planner.presets import load_preset, random_scenario
from planner.samples import build_world
from planner.scenario import parse_scenario
from planner.search import Status, solve
from planner.sensitivity import counterfactuals, sensitivity

from .enumerator import enumerate_plans, run_plan


@pytest.fixture(scope="module")
def mixed():
    inst = Instance.build(load_preset("case-mixed").model_copy(
        update={"simulation": load_preset("case-mixed").simulation.model_copy(update={"samples": 400})}))
    return inst, solve(inst)


def relaxed(s, gid, t_max):
    """A new document with one deadline changed, validated from scratch."""
    doc = s.model_dump(mode="json")
    next(x for x in doc["goals"] if x["id"] == gid)["t_max"] = t_max
    return parse_scenario(doc)


def test_every_reduction_is_non_negative_and_equals_the_enumerated_optimum(mixed):
    """Each row against the exhaustive enumerator (tests/planner/enumerator.py)
    on its relaxed scenario, on a bank built apart from the Instance: the
    relaxed deadline is the document's t_max + relax_s, the row's cost is the
    enumerated relaxed optimum, the reduction is computed from the two
    enumerated optima (and is never negative), and ``plan_changed`` is whether
    the base plan, run by the test simulator under the relaxed deadline, falls
    short of the relaxed optimum."""
    inst, base = mixed
    s = inst.scenario
    doc = s.model_dump(mode="json")
    world = build_world(s)
    c_star = enumerate_plans(s, world).cost
    rep = sensitivity(inst, base, workers=2)
    assert [r.goal for r in rep.rows] == [g["id"] for g in doc["goals"]]
    for row, g in zip(rep.rows, doc["goals"]):
        t_relaxed = g["t_max"] + doc["sensitivity"]["relax_s"]
        assert row.relaxed_t_max == t_relaxed
        rs = relaxed(s, row.goal, t_relaxed)
        ref = enumerate_plans(rs, world).cost
        assert row.cost == pytest.approx(ref, rel=1e-9)
        expected = (c_star - ref) / c_star * 100
        assert expected > -1e-9  # common random numbers: relaxing never costs more
        assert row.reduction_pct >= 0.0
        assert row.reduction_pct == pytest.approx(expected, abs=1e-7)
        again = run_plan(rs, world, base.best.actions)
        assert row.plan_changed == (not (again.feasible and again.cost <= ref * (1 + 1e-9)))
    assert any(r.plan_changed for r in rep.rows) and not all(r.plan_changed for r in rep.rows)


def test_parallel_and_serial_agree(mixed):
    inst, base = mixed
    a = sensitivity(inst, base, workers=1).to_dict()
    b = sensitivity(inst, base, workers=2).to_dict()
    assert a == b


def test_must_skip_goals_are_not_relaxed():
    s = random_scenario(5, 2, samples=200)
    s = parse_scenario({**s.model_dump(mode="json"), "constraints": {"must_skip": ["g2"]}})
    rep = sensitivity(Instance.build(s), workers=1)
    assert "g2" not in [r.goal for r in rep.rows] and len(rep.rows) == 4


def test_relaxing_never_costs_more_on_random_instances():
    for seed in range(4):
        inst = Instance.build(random_scenario(6, seed, samples=300))
        base = solve(inst)
        for row in sensitivity(inst, base, workers=1).rows:
            assert row.cost <= base.best.cost + 1e-9


def test_counterfactual_for_each_skipped_goal(mixed):
    """Against the enumerator and the test simulator: the goals explained are
    those the enumerated optimum skips; each counterfactual costs the enumerated
    optimum with that goal added to must_attempt, its plan (run by the
    simulator under that constraint) is feasible, does the goal and costs that;
    ``cost_change`` is against the enumerated optimum; ``drops`` are the goals
    whose simulated success falls by half a percent or more from the base
    plan, largest drop first, and ``dropped_goals`` those it no longer does."""
    inst, base = mixed
    s = inst.scenario
    world = build_world(s)
    ref = enumerate_plans(s, world)
    base_run = run_plan(s, world, ref.actions)
    assert base_run.skipped  # g1 on this preset
    cfs = counterfactuals(inst, base, workers=1)
    assert [c.goal for c in cfs] == base_run.skipped
    for c in cfs:
        doc = s.model_dump(mode="json")
        doc["constraints"]["must_attempt"] = [c.goal]
        forced = parse_scenario(doc)
        opt = enumerate_plans(forced, world).cost
        assert c.status == Status.OPTIMAL.value
        assert c.cost == pytest.approx(opt, rel=1e-9)
        assert c.cost_change == pytest.approx(opt - ref.cost, rel=1e-9, abs=1e-9)
        assert c.cost_change >= -1e-9  # forcing a goal never costs less
        got = run_plan(forced, world, c.plan.actions)
        assert got.feasible and c.goal in got.attempted
        assert got.cost == pytest.approx(opt, rel=1e-9)
        assert c.success == got.success[c.goal]
        drops = sorted(((base_run.success[g] - got.success[g], g) for g in base_run.success
                        if base_run.success[g] - got.success[g] >= 0.005),
                       key=lambda d: (-d[0], d[1]))
        assert [d["goal"] for d in c.drops] == [g for _, g in drops]
        for d, (drop, g) in zip(c.drops, drops):
            assert (d["before"], d["after"]) == (base_run.success[g], got.success[g])
            assert d["drop"] == pytest.approx(drop)
        assert c.dropped_goals == [g for g in base_run.attempted if g not in got.attempted]
        assert c.goal in c.reason


def test_counterfactual_explains_a_goal_the_robot_cannot_do():
    s = load_preset("case-mixed")
    doc = s.model_dump(mode="json")
    doc["simulation"]["samples"] = 200
    doc["goals"][0].update({"t_min": 0, "t_max": 30, "min_success": 0.5})  # g1: half a minute
    inst = Instance.build(parse_scenario(doc))
    base = solve(inst)
    assert "g1" in base.best.skipped
    cf = next(c for c in counterfactuals(inst, base, workers=1) if c.goal == "g1")
    assert cf.status == "infeasible" and cf.plan is None
    assert "cannot do g1" in cf.reason
    assert cf.infeasibility["best_success"]["g1"] == 0.0


def test_a_dead_worker_costs_no_result(mixed):
    import os
    import signal

    from planner.sensitivity import _POOL, relax_tasks, run_tasks

    inst, base = mixed
    tasks = relax_tasks(inst)
    serial = [r.best.cost for r in run_tasks(inst, tasks, workers=1)]
    run_tasks(inst, tasks[:2], workers=2)  # the pool is up
    for pid in list(_POOL.executor._processes):
        os.kill(pid, signal.SIGKILL)
    again = run_tasks(inst, tasks, workers=2)
    assert [r.best.cost for r in again] == serial
    # and the next call gets a working pool again
    assert [r.best.cost for r in run_tasks(inst, tasks, workers=2)] == serial


def test_a_worker_killed_in_the_middle_of_a_task_costs_no_result():
    """SIGKILL to the pool's worker while it solves its first task of the
    call (the shared counter says both processes have a task and the worker
    has finished none): its claimed task, and whatever else it would have
    taken, is solved in this process, every result is the serial one, and
    the next call gets a new pool."""
    import os
    import signal
    import threading
    import time

    from planner.sensitivity import _POOL, relax_tasks, run_tasks

    sc = random_scenario(8, 1, samples=1000)
    inst = Instance.build(sc, build_world(sc, samples=1000))
    tasks = relax_tasks(inst)
    serial = [r.best.cost for r in run_tasks(inst, tasks, workers=1)]
    run_tasks(inst, tasks[:2], workers=2)  # the pool is up
    pids = list(_POOL.executor._processes)
    state = _POOL.claims.state
    gen0 = state[0]
    seen: list[tuple[int, int]] = []

    def killer() -> None:
        end = time.monotonic() + 30
        while time.monotonic() < end:
            if state[0] > gen0 and state[1] >= 2:  # gen, next, total, done
                seen.append((int(state[1]), int(state[3])))
                for pid in pids:
                    os.kill(pid, signal.SIGKILL)
                return
            time.sleep(0.0005)

    th = threading.Thread(target=killer)
    th.start()
    again = run_tasks(inst, tasks, workers=2)
    th.join()
    assert seen and seen[0][1] == 0, seen  # killed before it finished any task
    assert [r.best.cost for r in again] == serial
    assert [r.best.cost for r in run_tasks(inst, tasks, workers=2)] == serial
    assert not set(_POOL.executor._processes) & set(pids)  # a new pool


def test_a_call_cut_short_by_an_error_leaves_the_pool_ready_for_the_next(mixed):
    """A progress callback that raises ends run_tasks with its error; the
    pool's running task is stopped and waited for, and the next call on the
    same pool gives the serial results, with the cancel event cleared."""
    from planner.search import Callbacks
    from planner.sensitivity import _POOL, relax_tasks, run_tasks

    class Boom(Callbacks):
        def on_progress(self, progress) -> None:
            raise RuntimeError("boom")

    inst, _ = mixed
    tasks = relax_tasks(inst)
    serial = [r.best.cost for r in run_tasks(inst, tasks, workers=1)]
    run_tasks(inst, tasks[:2], workers=2)  # the pool is up
    pids = list(_POOL.executor._processes)
    with pytest.raises(RuntimeError, match="boom"):
        run_tasks(inst, tasks, workers=2, callbacks=Boom())
    assert [r.best.cost for r in run_tasks(inst, tasks, workers=2)] == serial
    assert list(_POOL.executor._processes) == pids  # the same workers, not a new pool
    assert not _POOL.cancel.is_set()


def test_the_pools_threads_never_take_a_ctrl_c(mixed):
    """The threads the pool starts in this process (the executor's manager
    and its queue's feeder) block SIGINT, so a Ctrl-C always reaches the
    main thread (the one Python runs handlers in); the main thread does
    not block it."""
    import signal
    import threading

    from planner.sensitivity import close_pool, relax_tasks, run_tasks

    def blocked(tid: int) -> bool:
        with open(f"/proc/self/task/{tid}/status") as f:
            mask = next(int(line.split()[1], 16) for line in f if line.startswith("SigBlk:"))
        return bool(mask >> (signal.SIGINT - 1) & 1)

    inst, _ = mixed
    close_pool()
    before = {t.native_id for t in threading.enumerate()}
    run_tasks(inst, relax_tasks(inst), workers=2)
    started = [t for t in threading.enumerate() if t.native_id not in before]
    assert len(started) >= 2, started  # the manager thread and the feeder
    assert all(blocked(t.native_id) for t in started), started
    assert not blocked(threading.main_thread().native_id)


def test_two_calls_at_once_from_two_threads_both_give_the_serial_results(mixed):
    """Two calls at once from two threads (the pool serves one; the other
    solves in its own thread) both get every result right.  A correctness
    test: it would also pass if both shared the pool, the generations
    keeping their tasks apart."""
    import threading

    from planner.sensitivity import relax_tasks, run_tasks

    inst, _ = mixed
    tasks = relax_tasks(inst)
    serial = [r.best.cost for r in run_tasks(inst, tasks, workers=1)]
    out: dict[int, list] = {}

    def call(k: int) -> None:
        out[k] = [r.best.cost for r in run_tasks(inst, tasks, workers=2)]

    ths = [threading.Thread(target=call, args=(k,)) for k in range(2)]
    for th in ths:
        th.start()
    for th in ths:
        th.join()
    assert out == {0: serial, 1: serial}


@pytest.mark.parametrize("workers", [2, 3])
def test_parallel_and_serial_reviews_give_the_same_rows_costs_and_plans(workers):
    """The whole review (relax rows and counterfactuals in one run_tasks
    call): the tasks go out to the pool and the main process, and the rows,
    their costs, statuses and plans are those of the serial run."""
    from planner.review import review

    inst = Instance.build(load_preset("case-mixed"))
    a = review(inst, workers=1)
    b = review(inst, workers=workers)
    assert a.sensitivity.to_dict() == b.sensitivity.to_dict()
    assert [r.plan.actions for r in a.sensitivity.rows] == [r.plan.actions for r in b.sensitivity.rows]
    assert [c.to_dict() for c in a.skipped] == [c.to_dict() for c in b.skipped]
    assert a.skipped  # the preset skips a goal: the counterfactuals ran too
