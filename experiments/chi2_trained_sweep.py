"""Power of tests/test_technique_pairs.py's chi-square of trained light techniques: its
construction (the test's own helpers) at `N` samples per seed, for several seeds, with the
bins' quadrature at `--sub` sub-cells (the test: 4, coarse rule sub/2). Seed 0 draws the
test's own samples first (its stream at N = 2·10⁵), seeds ≥ 1 independent ones.

Measured (2026-12-18): spherical@trained p = 0.124 (N = 2·10⁵, the test's), 0.025, 0.444,
0.757 (N = 2·10⁶, seeds 0-2), 0.961 (N = 2·10⁷, seed 100): no collapse with N, so the
density matches the sampler (noncentrality at the test's N below 2.5 at 95%).

    python experiments/chi2_trained_sweep.py --n 2000000 --seeds 8 spherical@trained
"""

import argparse
import os
import sys
import zlib

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

import chi2_helpers as C  # noqa: E402
import render_helpers as H  # noqa: E402
import test_technique_pairs as T  # noqa: E402

from jaxmis.render import lights as L  # noqa: E402

CHUNK = 200_000  # the test's N: one compiled shape

T.CHI2_SET = ("bsdf", "area@trained", "spherical@trained", "area@uniform",
              "spherical@power", "spherical@uniform")


def bin_probabilities(technique, sub):
    """Per light, the fine bins' probabilities `[3, NU * NV]` and the shading point."""
    T._NODES = [C.quadrature(T.NU, T.NV, s, 3) for s in (sub, max(sub // 2, 1))]
    prepared, arrays, pixel, o, d, prim = T._chi2_setup()
    tech = prepared.techniques
    slot = tech.spelled.index(technique)
    u = jnp.full((3 * len(tech), 1), 0.5)
    sh = T._shading(arrays, tech, o, d, prim, pixel, u)
    x = np.array([float(c[0]) for c in sh.x])
    prim_light = np.asarray(prepared.arrays.prim_light)
    prob = []
    for light_id, (center, half, _) in enumerate(H.RECT_LIGHTS):
        dom = C.light_plane(L.rectangle(*T._rect_args(center, half), 1.0), x)
        face = int(np.flatnonzero(prim_light == light_id)[0])
        fine, _ = (b[slot].ravel() for b in T._bin_probabilities(
            arrays, o, d, prim, pixel, x, dom.m, dom.p, face, center[2], tech=tech,
            eps=prepared.tracer.epsilon))
        prob.append(fine)
    return np.concatenate(prob), x


def counts(technique, n, seed, x):
    prepared, arrays, pixel, o, d, prim = T._chi2_setup()
    tech = prepared.techniques
    slot = tech.spelled.index(technique)
    shading = jax.jit(T._shading, static_argnums=(1,))
    rng = np.random.default_rng([zlib.crc32(technique.encode()), seed])
    doms = [C.light_plane(L.rectangle(*T._rect_args(c, h), 1.0), x)
            for c, h, _ in H.RECT_LIGHTS]
    observed = np.zeros(3 * T.NU * T.NV, np.int64)
    for _ in range(n // CHUNK):
        u = jnp.asarray(rng.random((3 * len(tech), CHUNK)))
        sh = shading(arrays, tech, o, d, prim, pixel, u)
        light, ok = np.asarray(sh.light[slot]), np.asarray(sh.ok[slot])
        for light_id, dom in enumerate(doms):
            w = jax.tree.map(lambda a: a[ok & (light == light_id)], sh.directions[slot])
            bins = np.asarray(C.inverse(3, dom.m, dom.p, w, T.NU, T.NV))
            assert np.all(bins < T.NU * T.NV)
            cells = T.NU * T.NV
            observed[light_id * cells:(light_id + 1) * cells] += np.bincount(bins, minlength=cells)
    return observed


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("techniques", nargs="+")
    ap.add_argument("--n", type=int, default=2_000_000)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--sub", type=int, nargs="+", default=[4])
    a = ap.parse_args()
    for technique in a.techniques:
        probs = {}
        for sub in a.sub:
            probs[sub], x = bin_probabilities(technique, sub)
        for seed in range(a.first_seed, a.first_seed + a.seeds):
            obs = counts(technique, a.n, seed, x)
            line = [f"{technique} N={a.n} seed={seed}"]
            for sub, prob in probs.items():
                r = C.pearson(obs, prob, 0)
                line.append(f"sub={sub}: p={r.p_value:.3g} chi2={r.chi2:.1f}/{r.dof}")
            print("  ".join(line), flush=True)
        if len(a.sub) > 1:
            s0, s1 = a.sub[0], a.sub[-1]
            rel = np.abs(probs[s0] - probs[s1]) / np.maximum(probs[s1], 1e-300)
            print(f"{technique}: max rel bin change sub {s0}->{s1}: {rel.max():.3g}, "
                  f"sum {probs[s0].sum():.8f} vs {probs[s1].sum():.8f}", flush=True)


if __name__ == "__main__":
    main()
