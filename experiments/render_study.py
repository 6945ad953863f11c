"""Every MIS strategy on the built-in scenes, at equal samples and at equal time.

For each scene: a reference (power heuristic, high spp), then each method at `--spp` and each
method for the wall time the power heuristic took at `--spp`. Raw results only:
`results/render/<scene>/<budget>/<method>.exr` (+ `.json` sidecar with config, seed, timings).
`experiments/render_report.py` makes the tables and the HTML page from them.

Usage: python experiments/render_study.py [--scenes veach tilted many-lights] [--spp 16]
       [--ref-spp 1024] [--resolution 128x128] [--out results/render]
"""

import argparse
from pathlib import Path

from jaxmis import io
from jaxmis.estimators import make_strategy
from jaxmis.render.builtin import builtin_scene
from jaxmis.render.output import write_render
from jaxmis.render.render import RenderConfig, render


def _m(strategy, techniques, light_selection="uniform", **options):
    return {"strategy": make_strategy(strategy, **options),
            "techniques": tuple(techniques.split(",")), "light_selection": light_selection}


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


def _run(scene, method: dict, budget: dict, seed: int, path: Path, command_config: dict):
    config = RenderConfig(seed=seed, **method, **budget)
    result = render(scene, config)
    meta = io.run_metadata(seed=seed, config={"scene": scene.name, **command_config})
    write_render(result, path, {"run": meta})
    return result.stats


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--ref-spp", type=int, default=1024)
    parser.add_argument("--resolution", default="128x128")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("results/render"))
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    for name in args.scenes:
        scene = builtin_scene(name, width=width, height=height)
        out = args.out / name
        settings = vars(args) | {"out": str(args.out)}
        _run(scene, REFERENCE[name], {"spp": args.ref_spp}, 1000 + args.seed,
             out / "reference.exr", settings)
        walls = {}
        for method, spec in METHODS[name].items():
            stats = _run(scene, spec, {"spp": args.spp}, args.seed,
                         out / "equal-spp" / f"{method}.exr", settings)
            walls[method] = stats["wall_seconds"]
        # equal time: every method gets the (warm) time of the baseline at --spp
        budget = walls[TIME_BASELINE[name]]
        for method, spec in METHODS[name].items():
            _run(scene, spec, {"time_budget": budget}, args.seed,
                 out / "equal-time" / f"{method}.exr", settings)


if __name__ == "__main__":
    main()
