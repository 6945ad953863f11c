"""Throughput of one sweep of equal-spp renders in this process (`--workers 1`) and on local
clusters of 2 workers, pinned (each to its share of the CPUs, `jaxmis.sweep.pin_threads`) and
unpinned (every worker sees every CPU: XLA, Embree and the CPU devices oversubscribe).

The three stay open side by side; each first renders warm-up tasks (every worker imports
JAX and compiles the kernels: a fresh worker's cost, shown apart), then the rounds alternate
the configurations, each rendering the same tasks into a fresh folder. Prints the wall time
of each sweep and the throughput ratios to `--workers 1`.

    python benchmarks/bench_sweep.py [--scene box_area_v3] [--resolution 96x96] [--spp 16]
                                     [--tasks 8] [--rounds 2]
"""

import argparse
import contextlib
import shutil
import tempfile
import time
from pathlib import Path

from jaxmis import sweep
from jaxmis.sweep import Sweep, Task


def tasks(args, tag: str) -> list[Task]:
    width, height = (int(v) for v in args.resolution.split("x"))
    return [Task(f"{tag}/seed{k}.npy", args.scene,
                 {"strategy": "optimal", "techniques": "bsdf,spherical", "spp": args.spp,
                  "seed": k}, resolution=(width, height)) for k in range(args.tasks)]


def open_sweep(folder: Path, workers: int, pinned: bool) -> Sweep:
    run = Sweep(folder, workers=workers, progress=False)
    if workers > 1 and not pinned:  # the same cluster without the pinning variables
        from distributed import Client

        run._cluster = unpinned_cluster(workers)
        run._client = Client(run._cluster)
    return run


def timed(run: Sweep, todo) -> float:
    start = time.perf_counter()
    results = run.run(todo)
    failed = [r.error for r in results.values() if r.status != "done"]
    if failed:
        raise SystemExit(f"bench_sweep: {len(failed)} renders failed: {failed[0]}")
    return time.perf_counter() - start


def unpinned_cluster(workers: int):
    from distributed import Nanny, Scheduler, SpecCluster

    specs = {f"slot-{i}": {"cls": Nanny, "options": {"nthreads": 1,
                                                     "resources": {sweep.SLOT: 1}}}
             for i in range(workers)}
    return SpecCluster(workers=specs, scheduler={"cls": Scheduler, "options": {
        "dashboard": False, "dashboard_address": None}})


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="box_area_v3")
    parser.add_argument("--resolution", default="96x96")
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--tasks", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    scene_file = Path(__file__).resolve().parents[1] / "tests" / "scenes" / f"{args.scene}.xml"
    if scene_file.exists():  # a test scene by its stem
        args.scene = str(scene_file)
    configurations = {"in-process": (1, True), "2 pinned": (2, True), "2 unpinned": (2, False)}
    walls = {name: [] for name in configurations}
    with tempfile.TemporaryDirectory() as scratch, contextlib.ExitStack() as stack:
        scratch = Path(scratch)
        sweeps = {}
        for name, (workers, pinned) in configurations.items():
            sweeps[name] = stack.enter_context(open_sweep(scratch / name, workers, pinned))
            warm = timed(sweeps[name], tasks(args, "warm")[:2 * workers])
            print(f"{name}: start-up and warm-up {warm:.1f} s", flush=True)
        for round_ in range(args.rounds):
            for name, run in sweeps.items():
                wall = timed(run, tasks(args, f"round{round_}"))
                walls[name].append(wall)
                print(f"round {round_} {name}: sweep {wall:.1f} s", flush=True)
                shutil.rmtree(scratch / name / f"round{round_}")
    base = walls["in-process"]
    for name, values in walls.items():
        ratios = [b / v for b, v in zip(base, values)]
        print(f"{name}: sweep {', '.join(f'{v:.1f}' for v in values)} s; throughput vs "
              f"in-process {', '.join(f'{r:.2f}x' for r in ratios)}")


if __name__ == "__main__":
    main()
