"""The branch and bound with its forked partner (planner/search/partner.py):
the two halves of the open list searched at once give the exhaustive
enumerator's optimum and band, the limits and cancellation stop both, a
partner killed with SIGKILL has its half searched again, and no process is
left behind."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

import planner.search as search
from planner.plan import Instance, evaluate
from planner.presets import random_scenario
from planner.samples import build_world
from planner.search import Callbacks, Status, solve
from planner.search import bnb
from planner.search.bnb import BranchAndBound, greedy_plan
from planner.search.partner import Partner
from planner.search.stop import AnyOf, Cancelled, MaxRuntime

from .enumerator import enumerate_plans
from .test_band import with_band
from .test_enumerate import CASES, small_instance


def gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.fixture
def forks(monkeypatch):
    """The pids of the partners forked during the test (seen from the
    parent); each must be gone (reaped) when the search has returned."""
    pids: list[int] = []
    real = Partner.fork.__func__

    def fork(cls):
        p = real(cls)
        if not p.child:
            pids.append(p.other)
        return p

    monkeypatch.setattr(Partner, "fork", classmethod(fork))
    # the split asked at every expansion, so that small searches split too
    monkeypatch.setattr(bnb, "STOP_EVERY", 1)
    yield pids
    assert all(gone(pid) for pid in pids)


def at_once(elapsed):
    return []  # the partner at the first look with two open nodes


def wide(n, seed, samples=200):
    sc = random_scenario(n, seed, samples=samples, window_minutes=(10.0, 25.0))
    return Instance.build(sc, build_world(sc, samples=samples))


@pytest.mark.parametrize("k", CASES)
def test_split_search_matches_exhaustive_enumeration(k, forks):
    sc = small_instance(k)
    inst = Instance.build(sc)
    ref = enumerate_plans(sc, inst.world)
    alone = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst))
    res = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst), split=at_once)
    if not np.isfinite(ref.cost):
        assert res.status == Status.INFEASIBLE and res.best is None
        return
    assert res.status == Status.OPTIMAL
    check = evaluate(inst, res.best.actions)
    assert check.feasible, check.violations
    assert check.cost == pytest.approx(ref.cost, rel=1e-9, abs=1e-9)
    assert res.lower_bound == pytest.approx(ref.cost, rel=1e-9, abs=1e-9)


def test_the_split_happens_on_most_of_those_cases(forks):
    split = 0
    for k in [k for k in CASES if k % 6 >= 3]:  # 4 to 6 goals
        inst = Instance.build(small_instance(k))
        before = len(forks)
        BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst), split=at_once)
        split += len(forks) > before
    assert split >= 25  # 26 of the 33 when written (the others end before two nodes are open)


@pytest.mark.parametrize("k", [k for k in range(40) if k % 10 != 7])
def test_split_band_equals_enumerated_band(k, forks):
    sc = with_band(small_instance(k), band=[0.1, 0.25, 0.6][k % 3])
    inst = Instance.build(sc)
    ref = enumerate_plans(sc, inst.world)
    div = sc.diversity
    res = BranchAndBound(inst).solve(band=div.band, band_limit=div.band_limit, collect_band=True,
                                     incumbent_actions=greedy_plan(inst), split=at_once)
    if not np.isfinite(ref.cost):
        assert res.status == Status.INFEASIBLE and res.band == []
        return
    assert res.status == Status.OPTIMAL
    limit = (1 + div.band) * ref.cost + 1e-9
    expect = {key: c for key, c in ref.plans.items() if c <= limit}
    got = {tuple(p.attempted): p.cost for p in res.band}
    assert set(got) == set(expect)
    for key, c in got.items():
        assert c == pytest.approx(expect[key], rel=1e-9, abs=1e-9)


class Record(Callbacks):
    def __init__(self):
        self.progress, self.incumbents = [], []

    def on_progress(self, progress):
        self.progress.append(progress)

    def on_incumbent(self, cost, progress):
        self.incumbents.append(cost)


def test_split_counts_both_halves_and_reports_sound_progress(forks):
    inst = wide(10, 1)
    alone = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst))
    rec = Record()
    res = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst), split=at_once,
                                     callbacks=rec)
    assert len(forks) == 1
    assert alone.status == res.status == Status.OPTIMAL
    assert res.best.cost == pytest.approx(alone.best.cost, rel=1e-12)
    # both halves' expansions are counted: about the search's alone (the
    # halves lose each other's dominance tests, so somewhat more)
    assert 0.9 * alone.nodes <= res.nodes <= 2.0 * alone.nodes
    opt = res.best.cost * (1 + 1e-9)
    assert all(p.lower_bound <= opt for p in rec.progress)
    nodes = [p.nodes for p in rec.progress]
    assert nodes == sorted(nodes)
    assert rec.incumbents and min(rec.incumbents) == pytest.approx(res.best.cost, rel=1e-12)


def test_a_partner_killed_outright_has_its_half_searched_again(forks):
    inst = wide(10, 0)
    alone = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst))
    killed = []

    class Kill(Callbacks):
        def on_progress(self, progress):
            if forks and not killed:
                os.kill(forks[0], signal.SIGKILL)
                killed.append(progress.nodes)

    res = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst), split=at_once,
                                     callbacks=Kill())
    assert killed, "the search ended before the partner could be killed"
    assert res.status == Status.OPTIMAL
    assert res.best.cost == pytest.approx(alone.best.cost, rel=1e-12)
    assert res.lower_bound == pytest.approx(alone.best.cost, rel=1e-12)


def test_a_time_limit_stops_both_and_keeps_a_sound_bound(forks):
    inst = wide(12, 0)
    res = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst), split=at_once,
                                     stop=MaxRuntime(0.5))
    assert len(forks) == 1
    assert res.status == Status.FEASIBLE and res.stopped_by == "limit"
    assert res.elapsed_s < 5.0
    assert res.lower_bound <= res.best.cost
    assert res.best is not None and evaluate(inst, res.best.actions).feasible


def test_a_cancellation_stops_both(forks):
    inst = wide(12, 0)
    seen = []

    class Count(Callbacks):
        def on_progress(self, progress):
            seen.append(progress)

    res = BranchAndBound(inst).solve(
        incumbent_actions=greedy_plan(inst), split=at_once, callbacks=Count(),
        stop=AnyOf(Cancelled(lambda: len(seen) >= 3), MaxRuntime(30)))
    assert len(forks) == 1
    assert res.status == Status.CANCELLED and res.stopped_by == "cancelled"


def test_solve_forks_a_partner_on_two_cores_only(forks, monkeypatch):
    inst = wide(9, 0)
    monkeypatch.setattr(search, "SPLIT_AFTER_S", 0.0)
    monkeypatch.setattr(search, "LOCAL_BESIDE_AFTER_S", 0.0)
    monkeypatch.setattr(search, "LOCAL_BESIDE_STAGNATION", 0)  # done after its first descent
    one = solve(inst, workers=1, time_limit=60)
    assert forks == []
    solve(inst, workers=2, node_limit=10**6)
    assert forks == []  # a node limit is exact only in one process
    two = solve(inst, workers=2, time_limit=60)
    assert len(forks) == 1
    assert one.status == two.status == Status.OPTIMAL
    assert two.best.cost == pytest.approx(one.best.cost, rel=1e-12)


PARENT = r"""
import sys
from planner.plan import Instance
from planner.presets import random_scenario
from planner.samples import build_world
from planner.search.bnb import BranchAndBound, greedy_plan
from planner.search.partner import Partner

real = Partner.fork.__func__

def fork(cls):
    p = real(cls)
    if not p.child:
        print(p.other, flush=True)
    return p

Partner.fork = classmethod(fork)
sc = random_scenario(12, 0, samples=200, window_minutes=(10.0, 25.0))
inst = Instance.build(sc, build_world(sc, samples=200))
BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst), split=lambda el: [])
print("done", flush=True)
"""


def running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's zombie waits for whoever adopts it)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_partner_stops_when_its_parent_is_killed_outright():
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True,
                            cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
    child = None
    try:
        child = int(proc.stdout.readline())
        assert running(child)
        time.sleep(0.3)
        assert running(child)  # searching its half
        proc.kill()
        proc.wait()
        end = time.monotonic() + 10
        while running(child) and time.monotonic() < end:
            time.sleep(0.05)
        assert not running(child)
    finally:
        if proc.poll() is None:
            proc.kill()
        if child is not None and running(child):  # (the test failed): no search left behind
            os.kill(child, signal.SIGKILL)


def test_at_its_share_of_the_memory_the_search_goes_on_in_one_process(forks):
    inst = wide(10, 0)
    alone = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst))
    limit = int(1.2 * alone.peak_time_bytes)  # enough for one search, not for two halves
    one = BranchAndBound(inst, max_open_bytes=limit)
    ref = one.solve(incumbent_actions=greedy_plan(inst))
    assert ref.status == Status.OPTIMAL and ref.stopped_by is None
    bnb_ = BranchAndBound(inst, max_open_bytes=limit)
    res = bnb_.solve(incumbent_actions=greedy_plan(inst), split=at_once)
    assert len(forks) == 1
    assert bnb_.stats_partner["taken_back"] == "memory"
    assert res.status == Status.OPTIMAL and res.stopped_by is None
    assert res.best.cost == pytest.approx(ref.best.cost, rel=1e-12)
    assert res.peak_time_bytes <= limit * 1.05


@pytest.mark.parametrize("split", [None, at_once], ids=["alone", "split"])
def test_the_band_phase_once_reached_is_reported_to_the_end(split, forks, monkeypatch):
    # once the optimum is proven and the search only fills the band, every
    # later report says so, also while the parent waits for its partner's
    # half and in the last report (before: "search" again, which a person
    # watching the job saw as the search starting over)
    monkeypatch.setattr(bnb, "REPORT_EVERY_S", 0.0)
    inst = wide(8, 0)
    div = inst.scenario.diversity
    rec = Record()
    res = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst), split=split,
                                     collect_band=True, band=div.band,
                                     band_limit=div.band_limit, callbacks=rec)
    assert res.status == Status.OPTIMAL and len(res.band) > 1
    phases = [p.phase for p in rec.progress]
    assert phases[0] == "search" and "band" in phases
    first = phases.index("band")
    assert set(phases[first:]) == {"band"}, phases[first:]


def test_the_childs_last_word_is_read_after_a_send_to_it_failed():
    """The child sent its last word and ended; the parent, not having read
    it yet, sends it a new best cost, which fails (the pipe is closed).  Its
    last word must still be read: taken for lost, its half was searched
    again and its nodes left out of the count (seen in CI: progress went
    3,928 then 3,576 nodes)."""
    p = Partner.fork()
    if p.child:
        p.finish({"nodes": 7, "lower_bound": 1.5, "plans": []})  # never returns
    os.waitpid(p.other, 0)  # it has ended, its last word in the pipe
    for _ in range(3):
        p.send(("inc", 1.0))
    assert p.lost  # the send failed
    p.receive()
    assert p.final is not None and p.final["nodes"] == 7 and p.nodes == 7
    p.close(0.0)


def _ended(pid: int, within: float = 10.0) -> None:
    """Wait until process pid (a child not yet reaped) has ended."""
    import time

    end = time.monotonic() + within
    while time.monotonic() < end:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X"):
                    return
        except FileNotFoundError:
            return
        time.sleep(0.005)
    raise AssertionError(f"process {pid} still running after {within} s")


def test_a_half_done_is_not_searched_again_when_a_send_fails_before_its_last_word(
        forks, monkeypatch, tmp_path):
    """The parent reads the child's plans; the child then sends its last word
    and exits; handling the plans, the parent sends the best cost back, which
    fails (the pipe is closed).  The child's last word is in the pipe, unread:
    its half is done, and must not be taken back and searched again (seen
    under load: 6,682 nodes against 3,245 alone, its half counted twice, the
    search taken back as 'lost')."""
    import time

    inst = wide(10, 1)
    alone = BranchAndBound(inst).solve(incumbent_actions=greedy_plan(inst))
    real_receive, real_send, real_finish = Partner.receive, Partner.send, Partner.finish
    marker = tmp_path / "finishing"
    seen = {"waited": 0, "plans": 0, "failed": 0}

    def finish(self, final):  # (the child) its half searched: a pause before its last word
        marker.touch()
        time.sleep(0.3)
        real_finish(self, final)

    def receive(self, wait=0.0):
        if self.child or seen["waited"]:
            return real_receive(self, wait)
        # (the parent's first look) once the child has searched its half ...
        end = time.monotonic() + 30
        while not marker.exists() and time.monotonic() < end:
            time.sleep(0.005)
        out = real_receive(self, wait)  # ... its plans, not its last word ...
        _ended(self.other)  # ... which is in the pipe, unread, when the plans are handled
        seen["waited"] = 1
        seen["plans"] = sum(m[0] == "inc" for m in out) if self.final is None else -1
        return out

    def send(self, msg):
        lost = self.lost
        real_send(self, msg)
        seen["failed"] += self.lost and not lost and not self.child

    monkeypatch.setattr(Partner, "receive", receive)
    monkeypatch.setattr(Partner, "send", send)
    monkeypatch.setattr(Partner, "finish", finish)
    bb = BranchAndBound(inst)
    res = bb.solve(incumbent_actions=greedy_plan(inst), split=at_once)
    # the race, made to happen: plans read without the last word, a send failed
    assert len(forks) == 1 and seen["waited"] == 1 and seen["plans"] > 0 and seen["failed"] == 1
    assert bb.stats_partner["taken_back"] is None
    assert res.status == Status.OPTIMAL
    assert res.best.cost == pytest.approx(alone.best.cost, rel=1e-12)
    # each half counted once (1.59x alone in 136 runs; taken back: 1.73-2.06x)
    assert res.nodes <= 1.65 * alone.nodes
