"""Peak memory of a path render: the per-depth state's bytes (computed) against the peak RSS
measured.

    python experiments/path_memory.py [--resolution 1920x1080] [--spp 1] [--max-depth 7]
        [--techniques bsdf,area,spherical] [--layers] [--scene veach]

`path.path_state_bytes` counts the per-pixel buffers (every depth's strategy state, and with
`--layers` its finalized layers, the accumulators and the float64 images the film is
assembled in); the run's peak RSS (`getrusage`, the whole process: Python, XLA, Embree,
compiled kernels) is printed with it, and with the RSS after the imports and the scene's
preparation, so that the render's own share shows. max_depth 7 gives 6 depth states.
"""

import argparse
import resource

import jax.numpy as jnp

from jaxmis.render.builtin import builtin_scene
from jaxmis.render.path import depth_strategies, path_state_bytes
from jaxmis.render.render import RenderConfig, render


def peak_rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB on Linux


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="1920x1080")
    parser.add_argument("--spp", type=int, default=1)
    parser.add_argument("--max-depth", type=int, default=7)
    parser.add_argument("--techniques", default="bsdf,area,spherical")
    parser.add_argument("--strategy", default="optimal")
    parser.add_argument("--scene", default="veach")
    parser.add_argument("--layers", action="store_true")
    args = parser.parse_args()
    width, height = map(int, args.resolution.split("x"))
    config = RenderConfig(strategy=args.strategy, techniques=args.techniques, spp=args.spp,
                          integrator="path", max_depth=args.max_depth, layers=args.layers,
                          resolution=(width, height))
    scene = builtin_scene(args.scene, width=width, height=height)
    states = min(args.max_depth - 1, 8)
    counts = (1,) * len(config.techniques)
    computed = path_state_bytes(width * height, depth_strategies(config.strategy, states,
                                                                 None),
                                counts, args.layers, jnp.float32) / 2**30
    before = peak_rss_gib()
    r = render(scene, config, progress=True)
    print(f"{args.scene} {width}x{height} {args.spp} spp, {states} depth states, "
          f"{len(counts)} techniques, {args.strategy}, layers {args.layers}: per-pixel "
          f"buffers {computed:.2f} GiB (computed); peak RSS {peak_rss_gib():.2f} GiB "
          f"(before the render {before:.2f} GiB); {r.stats['wall_seconds']:.1f} s, "
          f"{r.stats['samples_per_second'] / 1e6:.3f} Msamples/s")


if __name__ == "__main__":
    main()
