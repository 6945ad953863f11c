"""experiments/teaser_optimum.py's exact per-pixel variances: the batched quadrature (all
points' shadow rays in one Embree call) against the per-point one, and the variance formulas
against the closed form where both techniques select alike (every MIS combination of two
copies of one technique is that technique with two samples: half its variance)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
T = pytest.importorskip("teaser_optimum")


def test_batched_quadrature_and_variances():
    from jaxmis.render.render import RenderConfig, prepare

    scene = T.teaser_hall(16, 16)
    prepared = prepare(scene, RenderConfig(techniques=T.AU, camera_jitter=False))
    pixels = np.array([200, 99, 104])  # floor, partition and back wall: all lit
    pts = T.camera_points(scene, prepared, pixels, T.fixed_jitter(pixels))
    lights = T.scene_lights(scene)
    F, S, A, _ = T.film_integrals(prepared.tracer, pts["x"], pts["n"], pts["rho"], lights,
                               chunk=2, progress=False)
    assert np.all(F.sum((1, 2)) > 0) and not pts["emitter"].any()
    for k in range(len(pixels)):
        Fk, Sk, Ak, _, _ = T.light_integrals(prepared.tracer, pts["x"][k], pts["n"][k],
                                             pts["rho"][k], lights)
        np.testing.assert_allclose(F[k], Fk, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(S[k], Sk, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(A, Ak, rtol=1e-12)
    uniform = np.full((len(pixels), 2, len(lights)), 1.0 / len(lights))
    var, _, total = T.pixel_variances(F, S * A[:, None], uniform)
    alone = (S * (A * len(lights))[:, None]).sum(1) - total**2
    for name in ("balance", "power", "optimal"):
        np.testing.assert_allclose(var[name], alone / 2, rtol=1e-9)
    rng = np.random.default_rng(0)  # a pmf of its own: optimal at most every heuristic
    q = np.stack([rng.dirichlet(np.ones(len(lights)), len(pixels)), uniform[:, 1]], 1)
    var, _, _ = T.pixel_variances(F, S * A[:, None], q)
    assert np.all(var["optimal"] <= np.minimum(var["balance"], var["power"]) * (1 + 1e-9))
