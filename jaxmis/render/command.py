"""`jaxmis render SCENE ...`: the command-line front of the renderer."""

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from .. import io
from ..cli import MAX_BETA, MAX_SEED, integer, output_file, real
from .integrator import LIGHT_SELECTIONS, TECHNIQUES
from .output import check_output_path, write_render
from .render import RenderConfig, render
from .scene import Scene
from .strategies import STRATEGIES


def load_any_scene(name: str) -> Scene:
    """A built-in scene by name, or a Mitsuba-format scene file (`.xml`)."""
    from .builtin import BUILTIN_SCENES, builtin_scene

    if name in BUILTIN_SCENES:
        return builtin_scene(name)
    if name.lower().endswith(".xml"):
        from ..mitsuba import load_scene

        return load_scene(name)
    raise ValueError(f"scene {name!r}: not a built-in scene ({', '.join(BUILTIN_SCENES)}) "
                     "and not a .xml scene file")


MAX_SIDE = 65536  # pixels per side of the image
MAX_RIDGE = 1e30  # the renderer's float32 would overflow on larger ridge weights


def _resolution(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH, e.g. 256x256, got {text!r}") from None
    if not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE):
        raise argparse.ArgumentTypeError(f"expected WxH with sides in [1, {MAX_SIDE}], "
                                         f"got {text!r}")
    return width, height


def _output(text: str) -> Path:
    try:
        return check_output_path(output_file(text))
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _techniques(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    unknown = [t for t in names if t not in TECHNIQUES]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown technique(s) {unknown or text!r}; expected a comma-separated list of "
            f"{', '.join(TECHNIQUES)}")
    return names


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
    budget.add_argument("--spp", type=integer(1), help="passes (samples per pixel; default: "
                        "scene's)")
    budget.add_argument("--time", type=real(0, low_open=True), dest="time_budget",
                        help="render for this many wall-clock seconds instead")
    p.add_argument("--seed", type=integer(0, MAX_SEED), default=0)
    p.add_argument("--resolution", type=_resolution, help="WxH (default: the scene's film)")
    p.add_argument("--beta", type=real(0, MAX_BETA, low_open=True), default=2.0,
                   help="power-heuristic exponent")
    p.add_argument("--cutoff", type=real(0, 1, low_open=True), default=0.1,
                   help="cutoff-heuristic threshold")
    p.add_argument("--ab-heuristic", default="balance", choices=("balance", "power"),
                   help="weights estimating A and b for the optimal strategies")
    p.add_argument("--update", type=integer(1), default=1,
                   help="optimal-progressive update step U")
    p.add_argument("--train-spp", type=integer(1), default=4, dest="train_passes",
                   help="optimal-trained: training passes (part of --spp)")
    p.add_argument("--fan-batch", type=integer(1), default=4, help="fan: passes per ridge batch")
    p.add_argument("--ridge", type=real(0, MAX_RIDGE), default=1.0,
                   help="fan: ridge weight lambda")
    p.add_argument("--layers", action="store_true",
                   help="also write per-pixel alpha, weights and variance estimates")
    p.add_argument("--out", required=True, type=_output, help="output .exr, .npy or .png")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run_render)


def run_render(args) -> int:
    try:
        return _render(args)
    except (ValueError, OSError) as error:  # bad input: a clear message, no traceback
        print(f"jaxmis render: {' '.join(str(error).split())}", file=sys.stderr)  # one line
        return 2
    except KeyboardInterrupt:  # SIGINT, SIGTERM: end the progress bar before the message
        for bar in list(tqdm._instances):
            bar.close()
        raise


def _render(args) -> int:
    config = RenderConfig(
        strategy=args.strategy, techniques=args.techniques, light_selection=args.light_selection,
        spp=args.spp, time_budget=args.time_budget, seed=args.seed, resolution=args.resolution,
        beta=args.beta, cutoff=args.cutoff, ab_heuristic=args.ab_heuristic, update=args.update,
        train_passes=args.train_passes, fan_batch=args.fan_batch, ridge=args.ridge,
        layers=args.layers)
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
