"""`jaxmis render SCENE ...`: the command-line front of the renderer."""

import argparse
import sys
from pathlib import Path

from .. import io
from .integrator import LIGHT_SELECTIONS, TECHNIQUES
from .output import check_output_path, write_render
from .render import RenderConfig, render
from .scene import Scene
from ..estimators import STRATEGIES, make_strategy


def load_any_scene(name: str) -> Scene:
    """A built-in scene by name, or a Mitsuba-format scene file (`.xml`)."""
    from .builtin import BUILTIN_SCENES, builtin_scene

    if name in BUILTIN_SCENES:
        return builtin_scene(name)
    if name.endswith(".xml"):
        from ..mitsuba import load_scene

        return load_scene(name)
    raise ValueError(f"scene {name!r}: not a built-in scene ({', '.join(BUILTIN_SCENES)}) "
                     "and not a .xml scene file")


def _resolution(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 256x256, got {text!r}") from None
    if width < 1 or height < 1:
        raise argparse.ArgumentTypeError(f"resolution must be positive, got {text!r}")
    return width, height


def _techniques(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    unknown = [t for t in names if t not in TECHNIQUES]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown technique(s) {unknown or text!r}; expected a comma-separated list of "
            f"{', '.join(TECHNIQUES)}")
    return names


STRATEGY_OPTIONS = ("beta", "cutoff", "ab", "update", "train", "batch", "ridge")


def add_render_parser(subparsers) -> None:
    p = subparsers.add_parser("render", help="render a scene with an MIS strategy",
                              description="Direct illumination with selectable techniques "
                              "and MIS strategies, per-pixel optimal MIS included.")
    p.add_argument("scene", help="built-in scene name (veach, tilted, many-lights) or .xml file")
    p.add_argument("--strategy", default="power", choices=STRATEGIES)
    p.add_argument("--techniques", type=_techniques, default=("bsdf", "spherical"),
                   help=f"comma-separated, of {', '.join(TECHNIQUES)} (default bsdf,spherical)")
    p.add_argument("--light-selection", default="uniform", choices=LIGHT_SELECTIONS)
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--spp", type=int, help="passes (samples per pixel; default: scene's)")
    budget.add_argument("--time", type=float, dest="time_budget",
                        help="render for this many wall-clock seconds instead")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resolution", type=_resolution, help="WxH (default: the scene's film)")
    # strategy options (None: the strategy's default); each applies to the strategies that
    # have the field named by `dest`
    p.add_argument("--beta", type=float, help="power exponent (power; optimal with "
                   "--ab-heuristic power); default 2")
    p.add_argument("--cutoff", type=float, help="cutoff-heuristic threshold (default 0.1)")
    p.add_argument("--ab-heuristic", dest="ab", choices=("balance", "power"),
                   help="optimal: weights estimating A and b (default balance)")
    p.add_argument("--update", type=int, help="optimal-progressive update step U (default 1)")
    p.add_argument("--train-spp", type=int, dest="train",
                   help="optimal-trained: training passes, part of --spp (default 4)")
    p.add_argument("--fan-batch", type=int, dest="batch",
                   help="fan: passes per ridge batch (default 4)")
    p.add_argument("--ridge", type=float, help="fan: ridge weight lambda (default 1)")
    p.add_argument("--layers", action="store_true",
                   help="also write per-pixel alpha, weights and variance estimates")
    p.add_argument("--out", required=True, type=Path, help="output .exr, .npy or .png")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run_render)


def run_render(args) -> int:
    try:
        return _render(args)
    except (ValueError, OSError) as error:  # bad input: a clear message, no traceback
        print(f"jaxmis render: {error}", file=sys.stderr)
        return 2


def _render(args) -> int:
    check_output_path(args.out)
    options = {k: getattr(args, k) for k in STRATEGY_OPTIONS if getattr(args, k) is not None}
    config = RenderConfig(
        strategy=make_strategy(args.strategy, **options), techniques=args.techniques,
        light_selection=args.light_selection, spp=args.spp, time_budget=args.time_budget,
        seed=args.seed, resolution=args.resolution, layers=args.layers)
    scene = load_any_scene(args.scene)
    result = render(scene, config, progress=not args.quiet)
    meta = io.run_metadata(seed=args.seed, config={"scene": args.scene, **result.stats["config"]})
    write_render(result, args.out, {"run": meta})
    s = result.stats
    print(f"{args.out}: {s['spp']} spp in {s['wall_seconds']:.2f} s, "
          f"{s['samples_per_second'] / 1e6:.2f} Msamples/s "
          f"(Embree {s['phase_seconds']['embree']:.2f} s, JAX {s['phase_seconds']['jax']:.2f} s)"
          + (f"; {s['warning']}" if "warning" in s else ""))
    return 0
