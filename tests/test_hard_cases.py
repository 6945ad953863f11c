"""Every strategy on the scenes that break optimal MIS (tests/hard_scenes.py), against
independent references: occlusion with penumbrae, a light behind a light, a sphere light
sinking below the horizon (failing area samples), a low-roughness conductor.

Each scene is rendered once per density mode (`RenderConfig.densities`: 'split', 'true')
through `render()` with every applicable technique; a recording
strategy captures the per-pass samples the driver hands over, so every strategy and every
technique subset is then evaluated on the same samples by the batch fold
(`jaxmis.estimators.run`). `test_render_is_the_fold_of_its_samples` checks that this is what
`render()` itself computes, and `test_streaming_equals_fold` that the per-pass updates and
the fold agree to 1e-12.

Bounds (fixed seeds): P = 1024 pixels replicate (nearly) the same integral; with each
pixel's variance layer v_k, the image-mean error has standard error se = sqrt(sum v_k) / P.
- Unbiased strategies: |mean error| < 4 se.
- `optimal` (direct) and `optimal-indep` are only consistent: alpha solves a system of
  estimated moments, E[inverse(A_hat) b_hat] is not inverse(A) b, and a second-order
  expansion around (A, b) gives E[F_T] = F + c / T + O(1 / T^2) after T passes (a ratio
  estimator's bias; at 256 spp on `stacked` +0.49% for optimal-indep, z = 6.6, and +0.26%,
  z = 5.6, for optimal, with every technique). The half-sample jackknife
  F_J = 2 F_T - (F_{T/2}' + F_{T/2}'') / 2 (the halves: passes 0-127 and 128-255) removes
  the c / T term, so E[F_J] = F + O(1 / T^2), and is tested as the unbiased ones are, with
  se = the pixels' empirical standard deviation of F_J - reference / sqrt(P) (within 4% of
  the variance layer's): no hand-set allowance. Measured |z| <= 1.9 on every scene and
  technique set; `test_jackknife_bound_rejects_half_percent_bias` shows a 0.5% bias fails
  the bound where se allows (on `stacked`, se = 0.05-0.08% of the value; on
  `sphere_horizon` with bsdf+area se = 0.65% and a 0.5% bias is not detectable).
- Variance layer: the pixels' empirical variance over the mean variance layer in [0.8, 1.25]
  (with 1024 replicates the sample variance has a relative standard error ~4-8%).
- Fan et al. is biased by design (see test_render.py); only its variance layer is checked.
"""

import dataclasses
import functools

import hard_scenes as HS
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmis import estimators as E
from jaxmis.render.render import RenderConfig, render

SIZE, SPP, SEED = HS.WIDTH, 256, 7
K_SIGMA = 4.0
CONSISTENT = ("optimal", "optimal-indep")  # O(1/T) bias: tested through the jackknife
TECHNIQUE_SETS = {
    "rect": [("bsdf", "area"), ("bsdf", "spherical"), ("bsdf", "spherical", "parallel"),
             ("area", "spherical", "parallel"), ("bsdf", "area", "spherical", "parallel")],
    "sphere": [("bsdf", "area"), ("bsdf", "spherical"), ("area", "spherical"),
               ("bsdf", "area", "spherical")],
}
MULTI = [name for name in E.STRATEGIES if name != "single"]


@dataclasses.dataclass(frozen=True)
class Recording(E.Strategy):
    """Wraps a strategy and keeps the samples `render()` hands it, pass by pass."""

    name = "recording"
    inner: E.Strategy = E.Balance()
    passes: list = dataclasses.field(default_factory=list, compare=False)

    def init(self, counts, batch, channels, dtype):
        return self.inner.init(counts, batch, channels, dtype)

    def add(self, counts, state, pdfs, f):
        self.passes.append((np.asarray(pdfs, np.float64), np.asarray(f, np.float64)))
        return self.inner.add(counts, state, pdfs, f)

    def add_passes(self, counts, state, pdfs, f, count):
        for j in range(count):
            state = self.add(counts, state, pdfs[j], f[j])
        return state

    def _add(self, counts, state, pdfs, f):
        return self.inner._add(counts, state, pdfs, f)

    def finalize(self, counts, state):
        return self.inner.finalize(counts, state)


@functools.cache
def recorded(scene: str, densities: str = "split"):
    """(render result, pdfs [P, T, S, N], f [P, T, S, 3], reference [P]) of `scene`."""
    rec = Recording()
    cfg = RenderConfig(strategy=rec, techniques=HS.TECHNIQUES[scene], spp=SPP, seed=SEED,
                       resolution=(SIZE, SIZE), layers=True, densities=densities)
    result = render(HS.SCENES[scene](), cfg, progress=False)
    assert result.stats["nonfinite_samples"] == 0
    passes = rec.passes[-SPP:]  # before them: the discarded warm-up pass
    pdfs = np.stack([p for p, _ in passes], 1)
    f = np.stack([f for _, f in passes], 1)
    reference = HS.reference_image(scene)
    return result, pdfs, f, reference


def evaluate(scene: str, techniques: tuple, strategy: E.Strategy, passes=slice(None),
             densities: str = "split"):
    """(image [P], variance layer [P], reference [P]) of `strategy` on the recorded samples
    of `techniques` (a subset of the scene's), of the `passes` given."""
    _, pdfs, f, reference = recorded(scene, densities)
    idx = [HS.TECHNIQUES[scene].index(t) for t in techniques]
    pdfs, f = pdfs[:, passes], f[:, passes]
    est = E.run(strategy, jnp.asarray(pdfs[:, :, idx][..., idx]), jnp.asarray(f[:, :, idx]),
                (1,) * len(idx))
    return np.asarray(est.value)[:, 0], np.asarray(est.layers["variance"])[:, 0], reference


def jackknifed(scene: str, techniques: tuple, strategy: E.Strategy, densities: str = "split",
               whole=None):
    """The half-sample jackknife of `strategy` per pixel: 2 F_T - (F_first + F_second) / 2,
    the halves being the first and the last SPP / 2 passes (`whole`: F_T, if evaluated)."""
    half = SPP // 2
    if whole is None:
        whole = evaluate(scene, techniques, strategy, densities=densities)[0]
    first = evaluate(scene, techniques, strategy, slice(None, half), densities)[0]
    second = evaluate(scene, techniques, strategy, slice(half, None), densities)[0]
    return 2 * whole - (first + second) / 2


def _cases():
    for densities in ("split", "true"):
        mode = "" if densities == "split" else "-true"
        for scene in HS.SCENES:
            kind = "sphere" if scene == "sphere_horizon" else "rect"
            for techniques in TECHNIQUE_SETS[kind]:
                for name in MULTI:
                    yield pytest.param(scene, techniques, name, densities,
                                       id=f"{scene}-{'+'.join(techniques)}-{name}{mode}")
            for technique in HS.TECHNIQUES[scene]:
                yield pytest.param(scene, (technique,), "single", densities,
                                   id=f"{scene}-{technique}-single{mode}")


@pytest.mark.parametrize("scene, techniques, name, densities", list(_cases()))
def test_strategy_matches_reference(scene, techniques, name, densities):
    image, variance, reference = evaluate(scene, techniques, E.make_strategy(name),
                                          densities=densities)
    assert np.all(np.isfinite(image)) and np.all(np.isfinite(variance))
    d = image - reference
    se = np.sqrt(variance.sum()) / d.size
    ratio = d.var(ddof=1) / variance.mean()
    label = f"{scene} {name} {'+'.join(techniques)} ({densities} densities)"
    assert 0.8 < ratio < 1.25, f"{label}: empirical variance / variance layer = {ratio:.3f}"
    if name == "fan":
        return
    if name in CONSISTENT:
        image = jackknifed(scene, techniques, E.make_strategy(name), densities, whole=image)
        d = image - reference
        se = d.std(ddof=1) / np.sqrt(d.size)
        label += " (jackknife)"
    bound = K_SIGMA * se
    assert abs(d.mean()) < bound, (
        f"{label}: image mean {image.mean():.5f} vs reference {reference.mean():.5f}: "
        f"error {d.mean():+.2e} ({d.mean() / reference.mean():+.3%}), bound {bound:.2e} "
        f"(se {se:.2e})")


@pytest.mark.parametrize("scale", [1.005, 0.995], ids=["+0.5%", "-0.5%"])
@pytest.mark.parametrize("techniques", [("bsdf", "area", "spherical", "parallel"),
                                        ("area", "spherical", "parallel")],
                         ids=["all", "light-only"])
@pytest.mark.parametrize("name", CONSISTENT)
def test_jackknife_bound_rejects_half_percent_bias(name, techniques, scale):
    """On `stacked` (where the O(1/T) bias is largest) the jackknife's bound is narrow
    enough that the jackknifed image scaled by 1 +- 0.5% fails it, while the plain
    estimate's own bias is detected at K_SIGMA (which the old allowance of 1.2% hid)."""
    image = jackknifed("stacked", techniques, E.make_strategy(name))
    reference = evaluate("stacked", techniques, E.Balance())[2]
    d = image - reference
    bound = K_SIGMA * d.std(ddof=1) / np.sqrt(d.size)
    biased = scale * image - reference
    assert abs(biased.mean()) >= bound, (
        f"{name} x {scale}: error {biased.mean() / reference.mean():+.3%} within the bound "
        f"{bound / reference.mean():.3%}")
    plain = evaluate("stacked", techniques, E.make_strategy(name))[0] - reference
    assert abs(plain.mean()) >= K_SIGMA * plain.std(ddof=1) / np.sqrt(plain.size), (
        f"{name}: the plain estimate's bias {plain.mean() / reference.mean():+.3%} is no "
        "longer detectable; is the jackknife still needed?")


def test_render_is_the_fold_of_its_samples():
    """The image `render()` wrote is the fold of the samples it handed the strategy (the
    plane sees no emitter directly, so the image is the strategy's value alone)."""
    result, pdfs, f, _ = recorded("occluded")
    est = E.run(E.Balance(), jnp.asarray(pdfs), jnp.asarray(f), (1,) * pdfs.shape[-1])
    np.testing.assert_allclose(result.image.reshape(-1, 3), np.asarray(est.value),
                               rtol=2e-6, atol=1e-7)


@pytest.mark.parametrize("name", list(E.STRATEGIES))
def test_streaming_equals_fold(name):
    """Per-pass `add` calls (as the renderer makes them) and the batch fold (`run`, a
    `lax.scan`) give the same estimate and layers on identical samples, to 1e-12."""
    _, pdfs, f, _ = recorded("stacked")
    idx = [0] if name == "single" else [0, 2, 3]
    p, v = pdfs[:64, :16][:, :, idx][..., idx], f[:64, :16][:, :, idx]
    strategy, counts = E.make_strategy(name), (1,) * len(idx)
    state = strategy.init(counts, (p.shape[0],), 3, jnp.float64)
    for t in range(p.shape[1]):
        state = strategy.add(counts, state, jnp.asarray(p[:, t]), jnp.asarray(v[:, t]))
    streamed = strategy.finalize(counts, state)
    folded = E.run(strategy, jnp.asarray(p), jnp.asarray(v), counts)
    np.testing.assert_allclose(streamed.value, folded.value, rtol=1e-12, atol=1e-14)
    for key, layer in streamed.layers.items():
        np.testing.assert_allclose(layer, folded.layers[key], rtol=1e-12, atol=1e-14,
                                   err_msg=key)


def test_occluded_light_samples_keep_only_their_own_density():
    """The recorded densities: an occluded (f = 0) sample has only its own technique's
    density; a visible one has every technique's (the light is seen by all of them)."""
    _, pdfs, f, _ = recorded("occluded")
    zero = np.all(f == 0, axis=-1)  # [P, T, S]
    assert zero[..., 1:].mean() > 0.2, "the board should hide a good part of the light"
    for s in range(pdfs.shape[2]):
        at = pdfs[:, :, s][zero[:, :, s]]
        assert np.all(at[:, s] > 0) and np.all(np.delete(at, s, axis=-1) == 0)
        seen = pdfs[:, :, s][~zero[:, :, s]]
        assert np.all(seen > 0), f"slot {s}: a visible sample lacks some technique's density"


def test_solve_status_is_reported():
    """Sidecar counts of the per-pixel solves; identical techniques (area and parallel of a
    light parallel to the plane) make the systems rank-deficient, which is counted and solved
    exactly, not failed."""
    cfg = RenderConfig(strategy="optimal", techniques=("area", "parallel"), spp=8, seed=1,
                       resolution=(8, 8), layers=True)
    unoccluded = HS._scene("plain", HS._light(*HS.OCCLUDED_LIGHT))
    stats = render(unoccluded, cfg, progress=False).stats
    counts = stats["solve_status"]
    assert sum(counts.values()) == 64 and counts["FAILED"] == 0, counts
    assert counts["RANK_DEFICIENT"] > 32, counts


@pytest.mark.parametrize("densities", ["split", "true"])
@pytest.mark.parametrize("scene", list(HS.SCENES))
def test_embree_path_hands_over_the_in_kernel_samples(scene, densities):
    """The Embree path, whose BSDF rays (with true densities, every technique's rays) are
    intersected with the emitters first and then tested for occlusion, gives the strategy
    the in-kernel path's samples (densities and integrand) on occluders, lights behind
    lights, a sphere light at the horizon and a glossy plate. Bound: at most 0.1% of the
    values differ by more than 1e-4 relative (rays through shared edges)."""
    from jaxmis.render.prepare import prepare

    samples = {}
    for intersect in ("kernel", "embree"):
        rec = Recording()
        cfg = RenderConfig(strategy=rec, techniques=HS.TECHNIQUES[scene], spp=4, seed=SEED,
                           resolution=(SIZE, SIZE), intersect=intersect, densities=densities)
        if intersect == "embree" and scene != "sphere_horizon":
            assert prepare(HS.SCENES[scene](), cfg).emitters_first is not None
        render(HS.SCENES[scene](), cfg, progress=False)
        samples[intersect] = [np.stack(a) for a in zip(*rec.passes[-4:])]  # pdfs, f
    for a, b in zip(samples["kernel"], samples["embree"]):
        assert np.any(a > 0)
        far = ~np.isclose(a, b, rtol=1e-4, atol=1e-6 * np.max(np.abs(a)))
        assert far.mean() <= 1e-3, f"{far.sum()} of {far.size} values differ"
