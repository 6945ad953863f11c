"""`jaxmis.sweep`: a tiny sweep on a local Dask cluster of 2 workers equals the in-process run
bit for bit, survives a worker killed mid-sweep, and a rerun computes nothing; bad tasks fail
alone."""

import json
import os
import signal
import threading
import time

import numpy as np
import pytest

from jaxmis import sweep
from jaxmis.sweep import Sweep, Task


def tiny_tasks() -> list[Task]:
    """Eight 8x6 renders (one kernel: each worker compiles once) and one equal-time render,
    which runs alone on its machine."""
    tasks = [Task(f"veach/optimal/seed{seed}.npy", "veach",
                  {"strategy": "optimal", "techniques": "bsdf,spherical", "spp": 2,
                   "seed": seed, "layers": seed == 1}, resolution=(8, 6))
             for seed in range(8)]
    return tasks + [Task("veach/equal-time/power.npy", "veach",
                         {"strategy": "optimal", "techniques": "bsdf,spherical",
                          "time_budget": 0.05}, resolution=(8, 6), exclusive=True)]


def images(folder, tasks):
    return {t.path: np.load(folder / t.path) for t in tasks if not t.exclusive}


def test_cpu_shares_and_pinning_variables():
    assert sweep.cpu_shares(2, [0, 1]) == [[0], [1]]
    assert sweep.cpu_shares(2, [0, 1, 2, 3, 4]) == [[0, 1], [2, 3, 4]]
    assert sweep.cpu_shares(3, [4, 5]) == [[4], [5], [4]]
    env = sweep.worker_environment([2, 3])
    assert env[sweep.PIN_VARIABLE] == "2,3" and env["OMP_NUM_THREADS"] == "2"


def test_bad_tasks_fail_alone(tmp_path, capsys):
    good = tiny_tasks()[0]  # the cluster test's kernel: compiled once in this process
    good = Task("good.npy", good.scene, good.config, good.resolution)
    bad = [Task("magic.npy", "veach", {"strategy": "magic", "spp": 1}),
           Task("missing.npy", str(tmp_path / "missing.xml"), {"spp": 1})]
    with Sweep(tmp_path, progress=False) as run:
        results = run.run([bad[0], good, bad[1]])
    assert [r.status for r in results.values()] == ["failed", "done", "failed"]
    assert "strategy" in results["magic.npy"].error and "magic" in results["magic.npy"].error
    assert "missing.xml" in results["missing.npy"].error
    err = capsys.readouterr().err
    assert "sweep: magic.npy: failed: ValueError" in err
    record = json.loads((tmp_path / "sweep.json").read_text())
    assert record["counts"] == {"done": 1, "skipped": 0, "failed": 2}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.npy", "good.npy.json",
                                                          "sweep.json"]


def test_local_cluster_equals_in_process_and_survives_a_killed_worker(tmp_path):
    tasks = tiny_tasks()
    with Sweep(tmp_path / "here", progress=False) as run:
        here = run.run(tasks)
        assert {r.status for r in here.values()} == {"done"}
        assert {r.status for r in run.run(tasks).values()} == {"skipped"}  # nothing computed
    with Sweep(tmp_path / "cluster", workers=2, progress=False) as run:
        client = run.client
        pids = client.run(os.getpid)
        slots = [a for a, w in client.scheduler_info(n_workers=-1)["workers"].items()
                 if w["resources"].get(sweep.SLOT)]
        killed = []

        def kill_one_busy_worker():
            """SIGKILL a slot worker as soon as it holds tasks of the sweep."""
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not killed:
                busy = [a for a, keys in client.processing(workers=slots).items() if keys]
                if busy:
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    killed.append(busy[0])
                time.sleep(0.01)

        killer = threading.Thread(target=kill_one_busy_worker)
        killer.start()
        there = run.run(tasks)
        killer.join()
        assert killed, "no slot worker held a task: nothing was killed"
        assert {r.status for r in there.values()} == {"done"}, \
            {p: r.error for p, r in there.items() if r.error}
        assert {r.status for r in run.run(tasks).values()} == {"skipped"}
    ours, theirs = images(tmp_path / "here", tasks), images(tmp_path / "cluster", tasks)
    for path in ours:
        np.testing.assert_array_equal(ours[path], theirs[path], err_msg=path)
    layers = "veach/optimal/seed1.npy.layers.npz"
    with np.load(tmp_path / "here" / layers) as a, np.load(tmp_path / "cluster" / layers) as b:
        assert sorted(a) == sorted(b) and all(np.array_equal(a[k], b[k]) for k in a)
    # where each task ran: render tasks on the pinned slot workers (one CPU each), the
    # equal-time one alone on the machine worker (every CPU)
    cpus = sorted(os.sched_getaffinity(0))
    for task in tasks:
        where = json.loads((tmp_path / "cluster" / (task.path + ".json")).read_text())["task"]
        assert where["host"] and where["worker"].startswith("tcp://")
        assert where["cpus"] == (cpus if task.exclusive else where["cpus"][:1]), where
        assert where["digest"] == here[task.path].digest
    record = json.loads((tmp_path / "cluster" / "sweep.json").read_text())
    assert record["counts"] == {"done": 0, "skipped": len(tasks), "failed": 0}


@pytest.mark.parametrize("change", [{"seed": 2}, {"spp": 8}, {"strategy": {"name": "power",
                                                                           "beta": 3.0}}])
def test_digest_covers_the_configuration(change):
    task = Task("x.npy", "veach", {"strategy": "power", "spp": 4, "seed": 1}, (8, 6))
    scene = sweep.scene_digest(sweep.load_task_scene(task)[0])
    changed = Task("x.npy", "veach", task.config | change, (8, 6))
    assert sweep.task_digest(task, scene, True) == sweep.task_digest(task, scene, True)
    assert sweep.task_digest(changed, scene, True) != sweep.task_digest(task, scene, True)
    assert sweep.task_digest(task, scene, False) != sweep.task_digest(task, scene, True)
    other = sweep.scene_digest(sweep.load_task_scene(Task("x", "veach", {}, (8, 7)))[0])
    assert other != scene
