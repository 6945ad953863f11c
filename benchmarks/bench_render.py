"""Render throughput: `veach` 256x256 at 16 spp with `power` and `optimal`, same run.

A sample is one pixel sample with one sample of each technique. Reports samples/s, the Embree
share of the time, and the optimal/power time ratio.

Usage: python benchmarks/bench_render.py [--scene veach] [--spp 16] [--techniques bsdf,spherical]
"""

import argparse

from jaxmis.render.builtin import builtin_scene
from jaxmis.render.render import RenderConfig, render


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scene", default="veach")
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--techniques", default="bsdf,spherical")
    parser.add_argument("--resolution", default="256x256")
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    scene = builtin_scene(args.scene, width=width, height=height)
    techniques = tuple(args.techniques.split(","))
    print(f"{args.scene} {width}x{height}, {args.spp} spp, techniques {techniques}")
    print("| strategy | wall s | Msamples/s | Embree share | JAX share | strategy share |")
    print("|---|---|---|---|---|---|")
    walls = {}
    for strategy in ("power", "optimal", "power", "optimal"):  # second round is warm
        config = RenderConfig(strategy=strategy, techniques=techniques, spp=args.spp)
        stats = render(scene, config, progress=False).stats
        walls[strategy] = stats["wall_seconds"]
        phases = stats["phase_seconds"]
        print(f"| {strategy} | {stats['wall_seconds']:.2f} | "
              f"{stats['samples_per_second'] / 1e6:.2f} | "
              f"{phases['embree'] / stats['wall_seconds']:.0%} | "
              f"{phases['jax'] / stats['wall_seconds']:.0%} | "
              f"{phases['strategy'] / stats['wall_seconds']:.0%} |")
    print(f"optimal / power time (warm): {walls['optimal'] / walls['power']:.2f}")


if __name__ == "__main__":
    main()
