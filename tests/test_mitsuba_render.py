"""The renderer against Mitsuba 3: converged jaxmis images match Mitsuba's `direct` integrator.

Three small scenes in Mitsuba syntax (`tests/scenes/`) cover sphere, rectangle and triangle-mesh
lights, diffuse (one- and two-sided), rough conductors (Beckmann and GGX), rough plastic
(Beckmann and GGX), analytic spheres, rectangles, cubes, a disk, an OBJ mesh, Mitsuba 0.5 and
3.0 syntax and the transform forms `lookat`, `matrix`, `translate`, `rotate` (axis given as
`x=`/`y=`/`z=` or `value`) and `scale` (`value` or per axis).

Both renderers run `B` independent batches (different seeds). For each 8x8 block and colour
channel the block means are compared with a bound derived from the measured noise:

    |mean_jaxmis - mean_mitsuba| <= K * sqrt(var_jaxmis + var_mitsuba)

where `var` is the variance of the block mean of the B-batch average, estimated from the
per-pixel sample variance across batches: `sum_p s_p^2 / (B * 64^2)` (pixels are independent,
so a block's estimate has 64 (B - 1) degrees of freedom). K = 4: with 3 scenes x 12 blocks x
3 channels = 108 comparisons, a Gaussian false alarm has probability ~0.7 %; the seeds are
fixed, so the test is deterministic. Image means (over all pixels and channels) must agree
within MEAN_Z sigma, sigma from the per-pixel variance across batches of both renderers
(`mean_sigma`), MEAN_Z = 3.40 (3 sigma Sidak-corrected to a 1 % family-wise false-alarm rate
over the 15 image-mean comparisons); this replaces a 1 % tolerance, about 7 sigma on
box_area_v3. On box_area_v3 the power heuristic's image-mean test renders 4 times the
block test's jaxmis spp (MEAN_SPP_FACTOR), so that sigma is 0.09 % of the value (measured
difference +0.05 %, z = +0.6) and the image scaled by 1 +- 0.5 % fails the bound (z = +6.2 /
-5.1, `test_image_mean_bound_rejects_half_percent_bias`). On meshlight_v05 and spheres_v05
(block-test spp: sigma 0.21 % and 0.16 %, differences -0.52 % and -0.22 %, z = -2.5 and
-1.4) a 0.5 % bias is not detectable at this cost: +0.5 % gives z = -0.1 and +1.8; at 4x
spp sigma is 0.12 % and 0.10 %, but the differences (-0.22 %, -0.33 %) plus 0.5 % still
give z = +2.3 and +1.6 (measured, not run: about 10 s more).

Mitsuba runs in `scalar_rgb` (works as installed); the module is skipped without mitsuba.
Light technique: jaxmis uses the one Mitsuba uses, 'spherical' (cone) for spheres, 'area'
(uniform position) for rectangles and triangles; each scene has one kind of light.
"""

import functools
import pathlib
import warnings

import numpy as np
import pytest
import scipy.stats

mi = pytest.importorskip("mitsuba")
try:
    mi.set_variant("scalar_rgb")
except Exception as e:  # pragma: no cover - a broken mitsuba install
    pytest.skip(f"mitsuba scalar_rgb unavailable: {e}", allow_module_level=True)

from jaxmis.mitsuba import SceneFileWarning, load_scene  # noqa: E402
from jaxmis.render.render import RenderConfig, render  # noqa: E402

SCENES = pathlib.Path(__file__).parent / "scenes"
BLOCK = 8
K = 4.0
BATCHES = 4
MEAN_SPP_FACTOR = {"box_area_v3.xml": 4}  # the image-mean test's jaxmis spp over the block
# test's (default 1: the block test's batches)

# scene file -> (jaxmis light technique, jaxmis spp per batch, Mitsuba spp per batch)
CASES = {
    "spheres_v05.xml": ("spherical", 128, 512),
    "box_area_v3.xml": ("area", 128, 512),
    "meshlight_v05.xml": ("area", 192, 512),
}


@functools.cache
def _mitsuba_batches(path: pathlib.Path, spp: int) -> np.ndarray:
    scene = mi.load_file(str(path))
    integrator = mi.load_dict({"type": "direct", "emitter_samples": 1, "bsdf_samples": 1})
    return np.stack([np.array(mi.render(scene, integrator=integrator, spp=spp, seed=1000 + b),
                              dtype=np.float64)[..., :3] for b in range(BATCHES)])


@functools.cache  # shared by the block, image-mean and filter tests
def _jaxmis_batches(path: pathlib.Path, technique: str, spp: int,
                    strategy: str = "power") -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("error", SceneFileWarning)  # these scenes load without caveats
        scene = load_scene(path)
    out = []
    for b in range(BATCHES):
        cfg = RenderConfig(strategy=strategy, techniques=("bsdf", technique), spp=spp, seed=b)
        out.append(np.asarray(render(scene, cfg, progress=False).image, np.float64))
    return np.stack(out)


def block_stats(batches: np.ndarray, block: int = BLOCK):
    """Block means `[H/b, W/b, 3]` of the batch average and their variances, from the
    per-pixel sample variance across batches."""
    n, h, w, c = batches.shape
    mean = batches.mean(0)
    var_pix = batches.var(0, ddof=1) / n  # variance of each pixel's batch average
    shape = (h // block, block, w // block, block, c)
    means = mean[:h // block * block, :w // block * block].reshape(shape).mean((1, 3))
    var = var_pix[:h // block * block, :w // block * block].reshape(shape).sum((1, 3))
    return means, var / block**4


@pytest.fixture(scope="module", params=sorted(CASES))
def rendered(request):
    name = request.param
    technique, jx_spp, mi_spp = CASES[name]
    path = SCENES / name
    return name, _jaxmis_batches(path, technique, jx_spp), _mitsuba_batches(path, mi_spp)


OPTIMAL = ("optimal", "optimal-progressive", "optimal-trained", "optimal-indep")
# image-mean bound: 3 sigma per comparison, Sidak-corrected to a 1 % family-wise false-alarm
# rate over the len(CASES) x (1 + len(OPTIMAL)) = 15 comparisons (power and every optimal
# strategy): |z| < 3.40
MEAN_Z = float(-scipy.stats.norm.ppf((1 - 0.99 ** (1 / (len(CASES) * (1 + len(OPTIMAL)))))
                                     / 2))


def mean_sigma(jx: np.ndarray, ref: np.ndarray) -> float:
    """The standard deviation of the difference of the two image means (all pixels and
    channels of the B-batch averages), from each pixel's sample variance across batches."""
    pixels = ref[0].size
    return float(np.sqrt((jx.var(0, ddof=1).sum() / len(jx) + ref.var(0, ddof=1).sum()
                          / len(ref)) / pixels**2))


def mean_z(name: str, scale: float = 1.0) -> float:
    """(jaxmis image mean x scale - Mitsuba's) / sigma, power heuristic at MEAN_SPP_FACTOR
    times the block test's spp."""
    technique, jx_spp, mi_spp = CASES[name]
    path = SCENES / name
    jx = _jaxmis_batches(path, technique, MEAN_SPP_FACTOR.get(name, 1) * jx_spp)
    ref = _mitsuba_batches(path, mi_spp)
    assert ref.mean() > 0
    return float((scale * jx.mean() - ref.mean()) / mean_sigma(scale * jx, ref))


@pytest.mark.parametrize("name", sorted(CASES))
def test_image_means_match(name):
    z = mean_z(name)
    assert abs(z) < MEAN_Z, f"{name}: image means differ by {z:+.2f} sigma (bound {MEAN_Z:.2f})"


@pytest.mark.parametrize("scale", [1.005, 0.995], ids=["+0.5%", "-0.5%"])
def test_image_mean_bound_rejects_half_percent_bias(scale):
    """On box_area_v3 the image-mean bound is narrow enough (sigma 0.09 % of the value) that
    jaxmis's image scaled by 1 +- 0.5 % fails it."""
    z = mean_z("box_area_v3.xml", scale)
    assert abs(z) >= MEAN_Z, f"x {scale}: z = {z:+.2f} within the bound {MEAN_Z:.2f}"


def test_block_means_match(rendered):
    assert_blocks_match(*rendered)


def assert_blocks_match(name, jx, ref):
    mj, vj = block_stats(jx)
    mr, vr = block_stats(ref)
    sigma = np.sqrt(vj + vr)
    # blocks without noise in either renderer (all background, or constant emission) must
    # agree to float32 rounding
    bound = K * sigma + 1e-5 * np.maximum(np.abs(mr), 1e-3)
    z = np.abs(mj - mr) / np.maximum(sigma, 1e-30)
    bad = np.argwhere(np.abs(mj - mr) > bound)
    assert not len(bad), (
        f"{name}: {len(bad)} of {z.size} block means differ by more than {K} sigma; worst "
        + "; ".join(f"block (row {i}, col {j}, ch {c}): jaxmis {mj[i, j, c]:.5g}, Mitsuba "
                    f"{mr[i, j, c]:.5g}, z = {z[i, j, c]:.1f}" for i, j, c in bad[:5]))


def test_block_stats_detects_a_bias():
    """The block test is not vacuous: a 3 % bias in one block at this noise level fails it."""
    rng = np.random.default_rng(0)
    a = 1.0 + 0.05 * rng.standard_normal((BATCHES, 24, 32, 3))
    b = 1.0 + 0.05 * rng.standard_normal((BATCHES, 24, 32, 3))
    b[:, :8, :8] *= 1.03
    ma, va = block_stats(a)
    mb, vb = block_stats(b)
    z = np.abs(ma - mb) / np.sqrt(va + vb)
    assert z[0, 0].min() > K and z.reshape(-1, 3)[1:].max() < K


@pytest.mark.parametrize("strategy", OPTIMAL)
@pytest.mark.parametrize("name", sorted(CASES))
def test_optimal_strategies_match_mitsuba(name, strategy):
    """Every optimal strategy (bsdf + the scene's light technique, at the power heuristic's
    spp) against Mitsuba's image: the image mean within MEAN_Z sigma (sigma from the per-pixel
    variance across batches of both renderers) and every block as in `test_block_means_match`.
    The scenes hold occluders, spheres sampled by cone, lights sampled by area over rough
    conductors and plastic: the cases where optimal MIS needs every technique's density."""
    technique, jx_spp, mi_spp = CASES[name]
    path = SCENES / name
    jx, ref = _jaxmis_batches(path, technique, jx_spp, strategy), _mitsuba_batches(path, mi_spp)
    sigma = mean_sigma(jx, ref)
    diff = jx.mean() - ref.mean()
    assert abs(diff) < MEAN_Z * sigma, (
        f"{name} {strategy}: image mean {jx.mean():.6g} vs Mitsuba {ref.mean():.6g} "
        f"({diff / ref.mean():+.3%}, {diff / sigma:+.1f} sigma)")
    assert_blocks_match(f"{name} {strategy}", jx, ref)


def test_gaussian_filter_matches_mitsuba(tmp_path):
    """Mitsuba's default `gaussian` reconstruction filter (stddev 0.5 px, radius 2 px) on the
    32x24 box scene, against Mitsuba's filtered image: image means within MEAN_Z sigma (and
    1 %), every 8x8 block within K sigma. The same jaxmis render with a box filter fails the block test (the filter
    blurs the light's and the objects' edges), so the test tells the filters apart."""
    import shutil

    for name in ("box_materials.xml", "pyramid.obj"):
        shutil.copy(SCENES / name, tmp_path / name)
    text = (SCENES / "box_area_v3.xml").read_text()
    assert text.count('<rfilter type="box"/>') == 1
    path = tmp_path / "box_area_gaussian.xml"
    path.write_text(text.replace('<rfilter type="box"/>', '<rfilter type="gaussian"/>'))
    technique, jx_spp, mi_spp = CASES["box_area_v3.xml"]
    jx = _jaxmis_batches(path, technique, jx_spp)
    ref = _mitsuba_batches(path, mi_spp)
    rel, z = jx.mean() / ref.mean() - 1, (jx.mean() - ref.mean()) / mean_sigma(jx, ref)
    assert abs(z) < MEAN_Z and abs(rel) < 0.01, f"image mean {100 * rel:+.2f} %, z = {z:+.2f}"
    assert_blocks_match("box_area_v3 with a gaussian filter", jx, ref)
    box = _jaxmis_batches(SCENES / "box_area_v3.xml", technique, jx_spp)
    with pytest.raises(AssertionError, match="block means differ"):
        assert_blocks_match("box filter against Mitsuba's gaussian", box, ref)


def test_layered_scene_renders_as_mitsuba():
    """The small version of Mitsuba's published layouts (tests/layouts/layered: includes in
    a subfolder, meshes named relative to the main file, a <path> folder, a forward-referenced
    emitter, a spectral reflectance, the default gaussian filter) rendered by both: image
    means within MEAN_Z sigma and 1 %, every 8x8 block within K sigma."""
    path = pathlib.Path(__file__).parent / "layouts" / "layered" / "main.xml"
    jx = _jaxmis_batches(path, "area", 128)
    ref = _mitsuba_batches(path, 512)
    rel, z = jx.mean() / ref.mean() - 1, (jx.mean() - ref.mean()) / mean_sigma(jx, ref)
    assert abs(z) < MEAN_Z and abs(rel) < 0.01, f"image mean {100 * rel:+.2f} %, z = {z:+.2f}"
    assert_blocks_match("layered", jx, ref)
