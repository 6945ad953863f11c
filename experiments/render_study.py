"""Every MIS strategy on the built-in scenes, at equal samples and at equal time.

For each scene: a reference (power heuristic, high spp), then each method at `--spp` and each
method for the wall time the scene's baseline (the power heuristic) took at `--spp`. Renders
are tasks of a `jaxmis.sweep.Sweep`: `--workers N` renders on a local cluster of N processes,
`--cluster ADDRESS` on a running Dask scheduler; the baseline's timed render and the
equal-time renders run alone on their machine; a rerun skips the renders whose results exist.
Raw results only: `results/render/<scene>/<budget>/<method>.exr` (+ `.json` sidecar with
config, seed, timings, where it ran; the EXRs hold the
α/weight layers), `results/render/sweep.json` (every task's outcome).
`experiments/render_report.py` makes the tables and the HTML page from them.

Usage: python experiments/render_study.py [--scenes veach tilted many-lights] [--spp 16]
       [--ref-spp 1024] [--resolution 128x128] [--out results/render] [--workers N]
       [--cluster ADDRESS]
"""

import argparse
import sys
from pathlib import Path

from jaxmis import sweep
from jaxmis.sweep import Sweep, Task


def _m(strategy, techniques, light_selection="uniform", **options):
    return {"strategy": {"name": strategy, **options},
            "techniques": techniques, "light_selection": light_selection}


# The methods per scene: named (strategy, techniques, options). The light techniques follow
# what applies to each scene's lights ('parallel' needs polygonal lights).
METHODS = {
    "veach": {
        "bsdf": _m("single", "bsdf"),
        "spherical": _m("single", "spherical"),
        "balance": _m("balance", "bsdf,spherical"),
        "power": _m("power", "bsdf,spherical"),
        "maximum": _m("maximum", "bsdf,spherical"),
        "cutoff": _m("cutoff", "bsdf,spherical"),
        "optimal": _m("optimal", "bsdf,spherical"),
        "optimal-power-ab": _m("optimal", "bsdf,spherical", ab="power"),
        "optimal-progressive": _m("optimal-progressive", "bsdf,spherical"),
        "optimal-trained": _m("optimal-trained", "bsdf,spherical"),
        "optimal-indep": _m("optimal-indep", "bsdf,spherical"),
        "fan": _m("fan", "bsdf,spherical"),
    },
    "tilted": {
        "spherical": _m("single", "spherical"),
        "parallel": _m("single", "parallel"),
        "power-bsdf-spherical": _m("power", "bsdf,spherical"),
        "balance": _m("balance", "spherical,parallel"),
        "power": _m("power", "spherical,parallel"),
        "power-area-spherical": _m("power", "area,spherical"),
        "optimal-area-spherical": _m("optimal", "area,spherical"),
        "optimal": _m("optimal", "spherical,parallel"),
        "optimal-progressive": _m("optimal-progressive", "spherical,parallel"),
        "optimal-trained": _m("optimal-trained", "spherical,parallel"),
        "fan": _m("fan", "spherical,parallel"),
    },
    "many-lights": {
        "power-uniform": _m("power", "bsdf,spherical"),
        "power-powersel": _m("power", "bsdf,spherical", light_selection="power"),
        "optimal-uniform": _m("optimal", "bsdf,spherical"),
        "optimal-powersel": _m("optimal", "bsdf,spherical", light_selection="power"),
        "balance-all": _m("balance", "bsdf,spherical", light_selection="all"),
        "optimal-all": _m("optimal", "bsdf,spherical", light_selection="all"),
    },
}
REFERENCE = {"veach": _m("power", "bsdf,spherical"), "tilted": _m("power", "spherical,parallel"),
             "many-lights": _m("power", "bsdf,spherical", light_selection="power")}
TIME_BASELINE = {"veach": "power", "tilted": "power", "many-lights": "power-uniform"}


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--ref-spp", type=int, default=1024)
    parser.add_argument("--resolution", default="128x128")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("results/render"))
    sweep.add_arguments(parser)
    args = parser.parse_args()
    resolution = tuple(int(v) for v in args.resolution.split("x"))

    def task(name, path, method, exclusive=False, **budget):
        return Task(f"{name}/{path}.exr", name,
                    method | budget | {"seed": args.seed, "layers": True},
                    resolution=resolution, exclusive=exclusive)

    with Sweep(args.out, workers=args.workers, cluster=args.cluster) as study:
        first = []
        for name in args.scenes:
            first.append(Task(f"{name}/reference.exr", name, REFERENCE[name]
                              | {"spp": args.ref_spp, "seed": 1000 + args.seed},
                              resolution=resolution))
            # the baseline's time at --spp is the equal-time budget: measured alone
            first += [task(name, f"equal-spp/{method}", spec, method == TIME_BASELINE[name],
                           spp=args.spp) for method, spec in METHODS[name].items()]
        done = study.run(first)
        timed = []
        for name in args.scenes:
            baseline = done[f"{name}/equal-spp/{TIME_BASELINE[name]}.exr"]
            if baseline.status == "failed":
                print(f"{name}: no equal-time renders (the baseline failed)", file=sys.stderr)
                continue
            budget = baseline.stats["wall_seconds"]
            timed += [task(name, f"equal-time/{method}", spec, True, time_budget=budget)
                      for method, spec in METHODS[name].items()]
        results = list(done.values()) + list(study.run(timed).values())
    return 1 if any(r.status == "failed" for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
