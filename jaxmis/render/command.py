"""`jaxmis render SCENE ...`: the command-line front of the renderer."""

import argparse
import sys
from pathlib import Path

from .. import io
from ..checks import argtype, output_file, real
from ..estimators import STRATEGIES, make_strategy, strategy_options
from .integrator import (
    TECHNIQUES,
    TRUE_DENSITIES_MAX_LIGHTS,
    parse_technique,
    technique_pairs,
    zero_floor_problem,
)
from .output import check_output_path, write_render
from .path import DEFAULT_CONTINUATION
from .render import CONFIG_CHECKS, STRATEGY_CHECKS, RenderConfig, render
from .scene import Scene


def load_any_scene(name: str, params: dict[str, str] | None = None) -> Scene:
    """A built-in scene by name, or a Mitsuba-format scene file (`.xml`) with `params` for its
    `$name` parameters (like `mitsuba -D name=value`)."""
    from .builtin import BUILTIN_SCENES, builtin_scene

    if name in BUILTIN_SCENES:
        if params:
            raise ValueError(f"-D: scene parameters apply to scene files, not to the built-in "
                             f"scene {name!r}")
        return builtin_scene(name)
    if name.lower().endswith(".xml"):
        from ..mitsuba import load_scene

        return load_scene(name, overrides=params)
    if name.lower().endswith(".pbrt"):
        from ..scenefile.pbrt import load_pbrt

        if params:
            raise ValueError("-D: pbrt files have no parameters")
        return load_pbrt(name).scene
    raise ValueError(f"scene {name!r}: not a built-in scene ({', '.join(BUILTIN_SCENES)}) "
                     "and not a .xml (Mitsuba) or .pbrt (pbrt-v3) scene file")


#: `jaxmis render`'s choices where neither the command line nor the scene file makes them
RENDER_DEFAULTS = {"strategy": "power", "techniques": ("bsdf", "spherical"),
                   "light_selection": "uniform"}


def _pbrt_scene(args):
    """A pbrt file's scene and the options its integrator maps to (`RENDER_DEFAULTS`'
    keys), or None for other scenes."""
    if not args.scene.lower().endswith(".pbrt") or args.scene_params:
        return None  # (-D on a pbrt file: load_any_scene refuses it)
    from ..scenefile.pbrt import load_pbrt

    loaded = load_pbrt(args.scene)
    return loaded.scene, {k: v for k, v in loaded.options.items() if k in RENDER_DEFAULTS}


def _output(text: str) -> Path:
    try:
        return check_output_path(output_file(text))
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _scene_param(text: str) -> tuple[str, str]:
    name, eq, value = text.partition("=")
    if not eq or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name.strip(), value


def _techniques(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    try:
        if not names:
            raise ValueError(f"no technique in {text!r}")
        for name in names:
            parse_technique(name)
    except ValueError as error:
        raise argparse.ArgumentTypeError(
            f"{str(error).removeprefix('techniques: ')}; expected a comma-separated list of "
            f"{', '.join(TECHNIQUES)}, a light technique optionally with @uniform, @power or "
            "@trained") from None
    return names


def _selection_floor(text: str) -> float:
    """`--selection-floor`: as `RenderConfig.selection_floor`; 0 is checked with the
    techniques (`_render`)."""
    try:
        if float(text) == 0:
            return 0.0
    except ValueError:
        pass
    return argtype(CONFIG_CHECKS["selection_floor"])(text)


# strategy field -> its option
STRATEGY_OPTIONS = {"beta": "--beta", "cutoff": "--cutoff", "ab": "--ab-heuristic",
                    "update": "--update", "train": "--train-spp", "batch": "--fan-batch",
                    "ridge": "--ridge"}

# trained-selection field -> its option
SELECTION_OPTIONS = {"selection_training": "--selection-training",
                     "selection_tile": "--selection-tile", "selection_floor": "--selection-floor"}


def add_render_parser(subparsers) -> None:
    p = subparsers.add_parser("render", help="render a scene with an MIS strategy",
                              description="Direct illumination with selectable techniques "
                              "and MIS strategies, per-pixel optimal MIS included.")
    from .builtin import BUILTIN_SCENES

    p.add_argument("scene", help=f"built-in scene name ({', '.join(BUILTIN_SCENES)}) or .xml "
                   "file")
    p.add_argument("-D", dest="scene_params", type=_scene_param, action="append", default=[],
                   metavar="NAME=VALUE", help="a value for the scene file's $NAME parameter "
                   "(overrides its <default>; like mitsuba -D); repeatable")
    p.add_argument("--strategy", choices=STRATEGIES,
                   help="default: a pbrt file's optimal-MIS integrator's heuristic, else power")
    p.add_argument("--techniques", type=_techniques,
                   help=f"comma-separated, of {', '.join(TECHNIQUES)} (default: a pbrt file's "
                   "optimal-MIS techniques, else bsdf,spherical); a light technique may carry "
                   "its own light selection: area@trained, area@uniform, spherical@power")
    p.add_argument("--light-selection", choices=CONFIG_CHECKS["light_selection"].values,
                   help="default: a pbrt file's lightsamplestrategy, else uniform")
    # trained-selection options (None: RenderConfig's default)
    p.add_argument("--selection-training", type=argtype(CONFIG_CHECKS["selection_training"]),
                   help="trained selection: training passes, discarded (default 8)")
    p.add_argument("--selection-tile", type=argtype(CONFIG_CHECKS["selection_tile"]),
                   help="trained selection: side in pixels of the tiles sharing a pmf "
                   "(default 8; 1: per pixel)")
    p.add_argument("--selection-floor", type=_selection_floor,
                   help="trained selection: weight of the uniform pmf (default 0.1; 0 only "
                   "with a light technique @uniform or @power, which samples every light)")
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--spp", type=argtype(CONFIG_CHECKS["spp"]),
                        help="passes (samples per pixel; default: the scene's)")
    budget.add_argument("--time", type=argtype(CONFIG_CHECKS["time_budget"]), dest="time_budget",
                        help="render for this many wall-clock seconds instead (kernel "
                        "compilation, on a discarded pass first, is not counted; the sidecar "
                        "gives it as compile_seconds)")
    p.add_argument("--seed", type=argtype(CONFIG_CHECKS["seed"]), default=0)
    p.add_argument("--resolution", type=argtype(CONFIG_CHECKS["resolution"]),
                   help="WxH (default: the scene's film)")
    # strategy options (None: the strategy's default); each applies to the strategies that
    # have the field named by `dest`
    p.add_argument("--beta", type=argtype(STRATEGY_CHECKS["beta"]),
                   help="power exponent (power; optimal with --ab-heuristic power); default 2")
    p.add_argument("--cutoff", type=argtype(STRATEGY_CHECKS["cutoff"]),
                   help="cutoff-heuristic threshold (default 0.1)")
    p.add_argument("--ab-heuristic", dest="ab", choices=STRATEGY_CHECKS["ab"].values,
                   help="optimal: weights estimating A and b (default balance)")
    p.add_argument("--update", type=argtype(STRATEGY_CHECKS["update"]),
                   help="optimal-progressive update step U (default 1)")
    p.add_argument("--train-spp", type=argtype(STRATEGY_CHECKS["train"]), dest="train",
                   help="optimal-trained: training passes, part of --spp (default 4)")
    p.add_argument("--fan-batch", type=argtype(STRATEGY_CHECKS["batch"]), dest="batch",
                   help="fan: passes per ridge batch (default 4)")
    p.add_argument("--ridge", type=argtype(STRATEGY_CHECKS["ridge"]),
                   help="fan: ridge weight lambda (default 1)")
    p.add_argument("--densities", choices=CONFIG_CHECKS["densities"].values, default="auto",
                   help="technique densities where a ray meets no light or another light "
                   "first: 'split' (first-hit; at zero integrand only the drawing technique's) "
                   "or 'true' (over the sphere of directions, every light a ray crosses; "
                   f"beyond {TRUE_DENSITIES_MAX_LIGHTS} lights direct on the Embree path "
                   "only, which enumerates each ray's crossings) or 'auto' (true up to "
                   f"{TRUE_DENSITIES_MAX_LIGHTS} lights, else split); default auto")
    p.add_argument("--integrator", choices=CONFIG_CHECKS["integrator"].inner.values,
                   help="'direct' (direct illumination) or 'path' (MIS at every path vertex); "
                   "default: the scene file's <integrator type=\"path\">, else direct")
    p.add_argument("--max-depth", type=argtype(CONFIG_CHECKS["max_depth"]),
                   help="path: the longest path in segments (Mitsuba's max_depth: 2 = direct "
                   "light, -1 = no limit); default: the scene file's, else -1")
    p.add_argument("--rr-depth", type=argtype(CONFIG_CHECKS["rr_depth"]),
                   help="path: Russian roulette from this depth on (default: the scene "
                   "file's, else 5)")
    p.add_argument("--optimal-depth", type=argtype(CONFIG_CHECKS["optimal_depth"]),
                   metavar="K", help="path: depths (vertices) from K on use the balance "
                   "heuristic on the same samples (default: every depth the strategy's; "
                   "strategies that weigh by alpha only)")
    p.add_argument("--continuation", choices=CONFIG_CHECKS["continuation"].inner.values,
                   help="path: continue along a fresh BSDF sample ('fresh') or the BSDF "
                   "technique's sample ('bsdf', one ray less per bounce); default "
                   f"{DEFAULT_CONTINUATION} (fresh without technique bsdf)")
    p.add_argument("--layers", action="store_true",
                   help="also write per-pixel alpha, weights, variance estimates and "
                   "non-finite sample counts")
    p.add_argument("--max-nonfinite", type=argtype(CONFIG_CHECKS["max_nonfinite"]),
                   default=1e-3,
                   help="fail (status 2, no output) when more than this fraction of the samples "
                   "is non-finite (default 1e-3); the message names their materials and lights")
    diag = p.add_argument_group("diagnostics", "change the integrand, to decompose variance")
    diag.add_argument("--no-camera-jitter", dest="camera_jitter", action="store_false",
                      help="one fixed camera sample per pixel, the same in every pass")
    diag.add_argument("--no-visibility", dest="visibility", action="store_false",
                      help="technique rays see the emitters only (unoccluded direct light; "
                      "camera rays still see everything)")
    p.add_argument("--checkpoint", type=output_file, metavar="PATH",
                   help="write the render's state to PATH (+ PATH.json) periodically, at the "
                   "end and when interrupted")
    p.add_argument("--checkpoint-every", type=real(0, low_open=True), default=60.0,
                   metavar="SECONDS", help="seconds between checkpoints (default 60)")
    p.add_argument("--resume", metavar="PATH",
                   help="continue the render checkpointed at PATH (same scene, options and "
                   "seed; --spp is the new total)")
    p.add_argument("--out", required=True, type=_output, help="output .exr, .npy or .png")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run_render)


def run_render(args) -> int:
    try:
        return _render(args)
    except (ValueError, OSError) as error:  # bad input: a clear message, no traceback
        print(f"jaxmis render: {' '.join(str(error).split())}", file=sys.stderr)  # one line
        return 2


def check_distinct_outputs(args) -> None:
    """Raise if the checkpoint (or the resumed one) is also an output of the run: its halves
    and the image's files would overwrite each other (resuming from the checkpoint written
    again is fine)."""
    outputs = {Path(args.out).resolve(): "--out"}
    outputs[Path(f"{args.out}.json").resolve()] = "--out's sidecar"
    outputs[Path(f"{args.out}.layers.npz").resolve()] = "--out's layers"
    for option, path in (("--checkpoint", args.checkpoint), ("--resume", args.resume)):
        if path is None:
            continue
        for half in (Path(path), Path(f"{path}.json")):
            clash = outputs.get(half.resolve())
            if clash is not None:
                raise ValueError(f"{option} {path}: its file {half} is also {clash}; give it "
                                 "another name")


def _render(args) -> int:
    check_distinct_outputs(args)
    pbrt = _pbrt_scene(args)
    for name, value in {**RENDER_DEFAULTS, **(pbrt[1] if pbrt else {})}.items():
        if getattr(args, name) is None:  # the command line's choice wins
            setattr(args, name, value)
    options = {k: getattr(args, k) for k in STRATEGY_OPTIONS if getattr(args, k) is not None}
    foreign = [STRATEGY_OPTIONS[k] for k in options if k not in strategy_options(args.strategy)]
    if foreign:
        raise ValueError(f"{', '.join(foreign)}: not an option of --strategy {args.strategy}")
    selection = {k: getattr(args, k) for k in SELECTION_OPTIONS
                 if getattr(args, k) is not None}
    pairs = technique_pairs(args.techniques, args.light_selection)
    if selection and all(sel != "trained" for _, sel in pairs):
        raise ValueError(f"{', '.join(SELECTION_OPTIONS[k] for k in selection)}: only with "
                         "--light-selection trained or a technique @trained")
    problem = (zero_floor_problem(args.techniques, args.light_selection)
               if selection.get("selection_floor") == 0 else None)
    if problem:
        raise ValueError(f"argument --selection-floor: expected "
                         f"{CONFIG_CHECKS['selection_floor'].expected}, got '0' ({problem})")
    config = RenderConfig(
        strategy=make_strategy(args.strategy, **options), techniques=args.techniques,
        light_selection=args.light_selection, spp=args.spp, time_budget=args.time_budget,
        seed=args.seed, resolution=args.resolution, layers=args.layers,
        max_nonfinite=args.max_nonfinite, camera_jitter=args.camera_jitter,
        visibility=args.visibility, densities=args.densities, integrator=args.integrator,
        max_depth=args.max_depth, rr_depth=args.rr_depth, optimal_depth=args.optimal_depth,
        continuation=args.continuation, **selection)
    scene = pbrt[0] if pbrt else load_any_scene(args.scene, dict(args.scene_params))
    result = render(scene, config, progress=not args.quiet, checkpoint=args.checkpoint,
                    checkpoint_seconds=args.checkpoint_every, resume=args.resume)
    scene_config = {"scene": args.scene, "scene_params": dict(args.scene_params)}
    meta = io.run_metadata(seed=args.seed, config={**scene_config, **result.stats["config"]})
    write_render(result, args.out, {"run": meta})
    s = result.stats
    print(f"{args.out}: {s['spp']} spp in {s['wall_seconds']:.2f} s, "
          f"{s['samples_per_second'] / 1e6:.2f} Msamples/s "
          f"(Embree {s['phase_seconds']['embree']:.2f} s, JAX {s['phase_seconds']['jax']:.2f} s)"
          + (f"; {s['warning']}" if "warning" in s else ""))
    return 0
