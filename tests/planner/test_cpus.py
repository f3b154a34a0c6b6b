"""The CPUs the planner sizes its processes by (``planner.search.usable_cpus``):
the affinity mask and a control group's CPU quota, not the host's count."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import planner.search as search
import planner.sensitivity as sensitivity
from planner.plan import Instance
from planner.presets import load_preset
from planner.search import cgroup_cpu_quota, usable_cpus
from planner.sensitivity import relax_tasks, run_tasks

ROOT = Path(__file__).resolve().parents[2]


def _tree(tmp_path: Path, files: dict[str, str], self_cgroup: str) -> tuple[str, str]:
    root = tmp_path / "cgroup"
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text + "\n")
    proc = tmp_path / "self_cgroup"
    proc.write_text(self_cgroup)
    return str(root), str(proc)


def test_cgroup_v2_quota_is_the_least_along_the_path(tmp_path):
    # a container's own group (path "/" in its namespace): 1.5 CPUs
    root, proc = _tree(tmp_path, {"cpu.max": "150000 100000"}, "0::/\n")
    assert cgroup_cpu_quota(root, proc) == pytest.approx(1.5)
    # a nested group without a limit under a parent of 3 CPUs, and one of 1
    root, proc = _tree(tmp_path / "b", {"cpu.max": "max 100000",
                                        "svc/cpu.max": "300000 100000",
                                        "svc/worker/cpu.max": "max 100000"},
                       "0::/svc/worker\n")
    assert cgroup_cpu_quota(root, proc) == pytest.approx(3.0)
    root, proc = _tree(tmp_path / "c", {"svc/cpu.max": "300000 100000",
                                        "svc/worker/cpu.max": "50000 50000"},
                       "0::/svc/worker\n")
    assert cgroup_cpu_quota(root, proc) == pytest.approx(1.0)


def test_no_quota_or_nothing_readable_is_none(tmp_path):
    root, proc = _tree(tmp_path, {"cpu.max": "max 100000"}, "0::/\n")
    assert cgroup_cpu_quota(root, proc) is None
    root, proc = _tree(tmp_path / "b", {"cpu.max": "garbage"}, "0::/\n")
    assert cgroup_cpu_quota(root, proc) is None
    assert cgroup_cpu_quota(str(tmp_path / "none"), str(tmp_path / "no_such_file")) is None
    # v1 with no limit (-1), as on this development machine
    root, proc = _tree(tmp_path / "c", {"cpu/cpu.cfs_quota_us": "-1",
                                        "cpu/cpu.cfs_period_us": "100000"}, "2:cpuacct:/\n1:cpu:/\n0::/\n")
    assert cgroup_cpu_quota(root, proc) is None


def test_cgroup_v1_quota_also_when_the_path_is_the_hosts(tmp_path):
    # docker on cgroup v1 without a cgroup namespace: /proc/self/cgroup names
    # the host's path, the mount is the container's own group
    root, proc = _tree(tmp_path, {"cpu,cpuacct/cpu.cfs_quota_us": "200000",
                                  "cpu,cpuacct/cpu.cfs_period_us": "100000"},
                       "4:cpu,cpuacct:/docker/0123abcd\n0::/\n")
    assert cgroup_cpu_quota(root, proc) == pytest.approx(2.0)


def test_usable_cpus_caps_the_affinity_by_the_quota_rounded_up(monkeypatch):
    affinity = len(os.sched_getaffinity(0))
    monkeypatch.setattr(search, "cgroup_cpu_quota", lambda: None)
    assert usable_cpus() == affinity
    monkeypatch.setattr(search, "cgroup_cpu_quota", lambda: 0.5)
    assert usable_cpus() == 1
    monkeypatch.setattr(search, "cgroup_cpu_quota", lambda: 1.0)
    assert usable_cpus() == 1
    monkeypatch.setattr(search, "cgroup_cpu_quota", lambda: 1.5)
    assert usable_cpus() == min(affinity, 2)
    monkeypatch.setattr(search, "cgroup_cpu_quota", lambda: 64.0)
    assert usable_cpus() == affinity


def test_a_process_bound_to_one_cpu_counts_one():
    """The real affinity mask (what ``taskset -c 0`` sets), in a process of its own."""
    code = ("import os, sys; sys.path.insert(0, sys.argv[1]); os.sched_setaffinity(0, {0})\n"
            "from planner.search import usable_cpus; print(usable_cpus(), os.cpu_count())")
    out = subprocess.run([sys.executable, "-c", code, str(ROOT)], capture_output=True,
                         text=True, check=True, timeout=120).stdout.split()
    assert out[0] == "1"
    if os.cpu_count() and os.cpu_count() > 1:
        assert int(out[1]) > 1, "os.cpu_count() is the host's: the case this guards"


@pytest.mark.parametrize("cpus", [1, 2])
def test_the_resolves_default_pool_follows_usable_cpus(monkeypatch, cpus):
    inst = Instance.build(load_preset("case-mixed"))
    tasks = relax_tasks(inst)[:3]
    monkeypatch.setattr(sensitivity, "usable_cpus", lambda: cpus)
    sizes = []
    get = sensitivity._POOL.get
    monkeypatch.setattr(sensitivity._POOL, "get", lambda world, n: sizes.append(n) or get(world, n))
    results = run_tasks(inst, tasks)
    assert sizes == ([] if cpus == 1 else [cpus - 1])
    assert [r.best.cost for r in results] == [r.best.cost for r in run_tasks(inst, tasks, workers=1)]


def _quota_group(tmp_name: str):
    """A real control group of the machine's with a CPU quota of 1 CPU: (its
    cgroup.procs, its directory), or None where none can be made (not root,
    no cpu controller)."""
    v1 = Path("/sys/fs/cgroup/cpu")
    v2 = Path("/sys/fs/cgroup")
    try:
        if (v1 / "cpu.cfs_quota_us").exists():
            d = v1 / tmp_name
            d.mkdir()
            (d / "cpu.cfs_period_us").write_text("100000")
            (d / "cpu.cfs_quota_us").write_text("100000")
            return d / "cgroup.procs", d
        if "cpu" in (v2 / "cgroup.subtree_control").read_text().split():
            d = v2 / tmp_name
            d.mkdir()
            (d / "cpu.max").write_text("100000 100000")
            return d / "cgroup.procs", d
    except OSError:
        return None
    return None


def test_a_process_in_a_group_with_a_quota_of_one_cpu_counts_one():
    """The machine's own cgroup (what docker --cpus 1 sets up), made for the
    test and removed after it."""
    made = _quota_group(f"fetchwise-test-{os.getpid()}")
    if made is None:
        pytest.skip("no control group with a CPU quota can be made here (needs root)")
    procs, d = made
    try:
        # the process moves itself into the group first
        code = ("import os, sys; sys.path.insert(0, sys.argv[1])\n"
                "open(sys.argv[2], 'w').write(str(os.getpid()))\n"
                "from planner.search import cgroup_cpu_quota, usable_cpus\n"
                "print(usable_cpus(), cgroup_cpu_quota())")
        out = subprocess.run([sys.executable, "-c", code, str(ROOT), str(procs)],
                             capture_output=True, text=True, check=True,
                             timeout=120).stdout.split()
        assert out == ["1", "1.0"]
    finally:
        d.rmdir()
