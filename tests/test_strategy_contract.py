"""The contract every combination strategy meets, run on the built-in ones and on the
examples of docs/extending.md (executed from the page, so it cannot rot); a new strategy is
added to `CONTRACT`.

The closed-form integral: F = int_0^1 (x^2 + 0.1) dx = 1/3 + 0.1 with two techniques, the
uniform density on [0, 1] and the linear one p(x) = 0.5 + x (sampled by inverting its
CDF), one sample each per iteration; R = 4096 independent replicates (a batch axis), fixed
seed. Bounds: |mean - F| < K * se, se = the replicates' standard deviation / sqrt(R), K = 4;
the replicates' variance over the mean variance layer in [0.85, 1.18] (the sample
variance's relative standard error is sqrt(2 / R) = 2.2%; the bounds are about 7 of it).
T = 128 iterations, so that K se is about 0.2% of F for the balance heuristic and a 0.5%
bias fails (`test_the_mean_test_rejects_a_half_percent_bias`). The consistent strategies
(`optimal`, `optimal-indep`: an O(1/T) bias, z = -4.8 and +6.7 at T = 64) are tested
through the half-sample jackknife 2 F_T - (F_first half + F_second half) / 2, which
removes the 1/T term (z = +0.8 and -1.5 at T = 64).
"""

import re
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
import render_helpers as H

from jaxmis import estimators as E
from jaxmis.render.render import RenderConfig, render

DOC = Path(__file__).parent.parent / "docs" / "extending.md"
K = 4.0
REPLICATES, ITERATIONS = 4096, 128  # 1M samples: K se ~ 0.2% of F for the balance heuristic
F = 1 / 3 + 0.1
COUNTS = (1, 1)


def doc_strategies() -> dict:
    """The classes the python block of docs/extending.md defines."""
    code = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    namespace = {}
    exec(compile(code, str(DOC), "exec"), namespace)
    return {name: namespace[name] for name in ("Blend", "TechniqueMean")}


DOCUMENTED = doc_strategies()
# strategy -> "unbiased", "consistent" (O(1/T) bias) or "biased" (no mean test)
CONTRACT = {
    E.Balance(): "unbiased", E.Power(): "unbiased", E.Cutoff(): "unbiased",
    E.Maximum(): "unbiased", E.OptimalProgressive(): "unbiased",
    E.OptimalTrained(): "unbiased", E.Optimal(): "consistent",
    E.OptimalIndependent(): "consistent", E.Fan(batch=1): "biased",
    DOCUMENTED["Blend"](): "unbiased", DOCUMENTED["TechniqueMean"](): "unbiased",
}
IDS = [s.name for s in CONTRACT]


def samples(iterations: int, seed: int = 11):
    """(pdfs [R, T, 2, 2], f [R, T, 2]) of the closed-form integral."""
    u = np.random.default_rng(seed).random((REPLICATES, iterations, 2))
    x = np.stack([u[..., 0], (np.sqrt(1 + 8 * u[..., 1]) - 1) / 2], -1)  # uniform, linear
    pdfs = np.stack([np.ones_like(x), 0.5 + x], -1)
    return jnp.asarray(pdfs), jnp.asarray(x**2 + 0.1)


def folded(strategy, iterations):
    pdfs, f = samples(iterations)
    return E.run(strategy, pdfs, f, COUNTS)


def jackknifed(strategy, iterations) -> np.ndarray:
    """2 F_T - (F_first + F_second) / 2 per replicate, the halves being T / 2 iterations."""
    pdfs, f = samples(iterations)
    half = iterations // 2
    whole, first, second = (np.asarray(E.run(strategy, pdfs[:, part], f[:, part], COUNTS).value)
                            for part in (slice(None), slice(None, half), slice(half, None)))
    return 2 * whole - (first + second) / 2


@pytest.mark.parametrize("strategy", CONTRACT, ids=IDS)
def test_streaming_equals_fold(strategy):
    pdfs, f = samples(ITERATIONS)
    pdfs, f = pdfs[:64, :16], f[:64, :16, ..., None]
    state = strategy.init(COUNTS, (64,), 1, jnp.float64)
    for t in range(16):
        state = strategy.add(COUNTS, state, pdfs[:, t], f[:, t])
    streamed = strategy.finalize(COUNTS, state)
    fold = E.run(strategy, pdfs, f, COUNTS)
    np.testing.assert_allclose(streamed.value, fold.value, rtol=1e-12, atol=1e-14)
    assert set(streamed.layers) == set(fold.layers) and "variance" in streamed.layers
    for key, layer in streamed.layers.items():
        np.testing.assert_allclose(layer, fold.layers[key], rtol=1e-12, atol=1e-14,
                                   err_msg=key)


@pytest.mark.parametrize("strategy", [s for s, kind in CONTRACT.items() if kind != "biased"],
                         ids=[s.name for s, kind in CONTRACT.items() if kind != "biased"])
def test_unbiased_on_a_closed_form_integral(strategy):
    if CONTRACT[strategy] == "consistent":
        value = jackknifed(strategy, ITERATIONS)
    else:
        value = np.asarray(folded(strategy, ITERATIONS).value)
    assert np.all(np.isfinite(value))
    err, se = value.mean() - F, value.std(ddof=1) / np.sqrt(value.size)
    assert abs(err) < K * se, f"{strategy.name}: mean - F = {err:+.2e}, bound {K} * {se:.2e}"


@pytest.mark.parametrize("strategy", CONTRACT, ids=IDS)
def test_variance_layer_is_calibrated(strategy):
    est = folded(strategy, ITERATIONS)
    ratio = np.var(np.asarray(est.value), ddof=1) / np.mean(np.asarray(est.layers["variance"]))
    assert 0.85 < ratio < 1.18, f"{strategy.name}: replicate variance / layer = {ratio:.3f}"


@pytest.mark.parametrize("name", sorted(DOCUMENTED))
def test_renders_the_closed_form_scene(name):
    """The documented strategies through `render()`: the closed-form rectangle scene of
    tests/render_helpers.py, 8 x 8 pixels, 64 spp, within K se of the closed form."""
    config = RenderConfig(strategy=DOCUMENTED[name](), techniques="bsdf,spherical", spp=64,
                          seed=4, layers=True)
    result = render(H.rect_scene(), config, progress=False)
    image = result.image[..., 0].astype(np.float64)
    assert np.all(np.isfinite(image)) and result.stats["strategy"] == DOCUMENTED[name].name
    expected = H.expected_image(H.rect_radiance)
    err = (image - expected).mean()
    se = np.sqrt(result.layers["variance"][..., 0].astype(np.float64).sum()) / image.size
    assert abs(err) < K * se, f"{name}: error {err:+.3e}, bound {K} * {se:.3e}"
    assert se < 0.05 * expected.mean(), f"se {se:.2e} too large to test"


def test_the_mean_test_rejects_a_half_percent_bias():
    """A heuristic whose weights sum to 1.005 (a 0.5% bias) fails the mean test: its bound
    K se is below 0.25% of F."""

    class Inflated(E.Balance):
        name = "inflated"

        def weights(self, pdfs, counts):
            return 1.005 * super().weights(pdfs, counts)

    value = np.asarray(folded(Inflated(), ITERATIONS).value)
    err, se = value.mean() - F, value.std(ddof=1) / np.sqrt(value.size)
    assert K * se < 0.0025 * F, f"bound {K * se / F:.3%} of F"
    assert abs(err) >= K * se, f"mean - F = {err:+.2e} within {K} * {se:.2e}"
