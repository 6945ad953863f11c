"""The path integrator (`jaxmis.render.path`) against independent references.

- Closed form: a closed cube whose walls and inner sphere all emit `LE` and reflect
  diffusely with albedo `RHO` (`path_scenes.furnace`) has the same radiance everywhere,
  so max_depth D gives `LE * sum_{k<D} RHO^k` and vertex v's direct light `LE RHO^(v+1)`;
  without a limit (Russian roulette) `LE / (1 - RHO)`. Bounds: 4 standard errors of the
  image (or depth layer) mean, the standard error from the spread of its pixels (independent
  samples; at the closed form every pixel's expectation is the same), plus 1e-5 relative
  for float32 rounding where the estimator has no variance.
- `max_depth` 2 is direct illumination: the same samples give `direct`'s image exactly.
- Mitsuba 3's `path` (scalar_rgb) on `box_area_v3.xml` (Embree path; indirect light adds
  10 % to the direct image at max_depth 4), references cached by
  `experiments/path_reference.py` (4 batches of 4096 spp): for the power heuristic and the
  optimal strategy, the image mean within MEAN_Z sigma (3 sigma Sidak-corrected over the
  two comparisons to 1 % family-wise) and within 0.3 %, and every 8x8 block within K = 4
  sigma, sigma from the per-pixel variance across batches of both renderers, as
  `test_mitsuba_render.py` compares with Mitsuba's `direct`. At 4 x 64 spp sigma is 0.2 %
  of the mean (measured differences with continuation 'fresh' -0.07 % power, -0.08 %
  optimal, largest block 3.0 sigma; the test runs the default, 'bsdf').
"""

import dataclasses
import pathlib

import numpy as np
import pytest
import scipy.stats

from jaxmis import io
from jaxmis.render.render import RenderConfig, render
from path_scenes import furnace, inward
from test_mitsuba_render import assert_blocks_match, mean_sigma

RHO, LE = 0.5, 1.0
BASE = RenderConfig(techniques=("bsdf", "area"), spp=64, seed=3, integrator="path",
                    layers=True)
#: the teaser's trained selection next to a uniform partner, floor 0 and floor 0.1 (light
#: selection 'trained'): the same technique slots, hence the same compiled kernels
TRAINED_PAIRS = {"techniques": ("bsdf", "area@trained", "area@uniform"), "selection_floor": 0.0}
TRAINED_FLOOR = TRAINED_PAIRS | {"light_selection": "trained", "selection_floor": 0.1}


def closed_form(max_depth: int) -> float:
    return LE / (1 - RHO) if max_depth < 0 else LE * sum(RHO**k for k in range(max_depth))


@pytest.fixture(scope="module")
def scene():
    s = furnace(RHO, LE)
    assert inward(s)
    return s


def within(values: np.ndarray, expected: float, what: str) -> None:
    mean = float(values.mean())
    stderr = float(values.std(ddof=1) / np.sqrt(values.size))
    bound = 4 * stderr + 1e-5 * abs(expected)
    assert abs(mean - expected) <= bound, (f"{what}: {mean:.6g} vs closed form {expected:.6g} "
                                           f"(bound {bound:.3g}, stderr {stderr:.3g})")


@pytest.mark.parametrize("strategy,max_depth,continuation", [
    ("power", 4, "fresh"), ("optimal", 4, "fresh"), ("power", -1, "fresh"),
    ("optimal", 4, "bsdf"), ("power", -1, "bsdf")])
def test_furnace_matches_closed_form_per_depth(scene, strategy, max_depth, continuation):
    """Both continuations (a fresh BSDF sample, the BSDF technique's own) give every depth's
    closed form, for the power heuristic and the optimal strategy."""
    r = render(scene, dataclasses.replace(BASE, strategy=strategy, max_depth=max_depth,
                                          continuation=continuation), progress=False)
    assert r.stats["continuation"] == continuation
    lum = r.image.mean(-1)
    within(lum, closed_form(max_depth), f"{strategy} max_depth {max_depth} image")
    depths = r.stats["depths"]
    assert [d["depth"] for d in depths] == list(range(len(depths)))
    assert len(depths) == (3 if max_depth == 4 else 8)
    for d in depths:  # vertex v gathers RHO^(v+1) LE
        within(r.layers[f"depth{d['depth']}"].mean(-1), LE * RHO ** (d["depth"] + 1),
               f"{strategy} depth {d['depth']}")
    within(r.layers["emission"].mean(-1), LE, "emission seen directly")
    if max_depth < 0:  # past the depth states: the balance tail, RHO^9 / (1 - RHO) LE
        within(r.layers["tail"].mean(-1), LE * RHO**9 / (1 - RHO), "tail")
    else:
        assert not r.layers["tail"].any()
    # the per-depth contributions sum to the image
    total = r.layers["emission"] + r.layers["tail"] + sum(r.layers[f"depth{d['depth']}"]
                                                          for d in depths)
    np.testing.assert_allclose(total, r.image, rtol=1e-5)
    if strategy == "optimal":
        assert all(d["solve_status"]["FAILED"] == 0 for d in depths)
        assert "depth0.alpha" in r.layers and "depth2.status" in r.layers


@pytest.mark.parametrize("strategy,selection", [
    ("power", TRAINED_PAIRS), ("optimal", TRAINED_PAIRS), ("power", TRAINED_FLOOR),
    ("optimal", TRAINED_FLOOR)], ids=["power-pairs", "optimal-pairs", "power-floor",
                                      "optimal-floor"])
def test_trained_selection_matches_closed_form(scene, strategy, selection, tmp_path):
    """Trained light selection with integrator 'path' (every vertex takes its pixel's pmf,
    trained at the primary vertex as `direct`'s): every depth's closed form within 4
    standard errors. The pmf is reproducible from the seed: a checkpoint resumes (its key
    holds the pmf's digest) to the same image."""
    config = dataclasses.replace(BASE, strategy=strategy, max_depth=4, **selection)
    ck = tmp_path / "ck.npz" if strategy == "power" else None
    r = render(scene, config, progress=False, checkpoint=ck)
    assert r.stats["selection_training"]["floor"] == selection["selection_floor"]
    within(r.image.mean(-1), closed_form(4), f"{strategy} trained image")
    for v in range(3):
        within(r.layers[f"depth{v}"].mean(-1), LE * RHO ** (v + 1), f"{strategy} depth {v}")
    if ck is not None:
        resumed = render(scene, config, progress=False, resume=ck)
        assert resumed.stats["resumed_from_spp"] == 64
        np.testing.assert_array_equal(resumed.image, r.image)


def test_max_depth_2_is_direct_illumination(scene):
    """The path integrator's vertex 0 takes the pass's own samples: max_depth 2 gives the
    direct integrator's image (the same numbers, not only the same expectation), with a
    uniform light technique and a trained one (the same pmf: the same training), and the
    file-less default integrator is 'direct'."""
    config = dataclasses.replace(BASE, layers=False, **TRAINED_PAIRS)
    path = render(scene, dataclasses.replace(config, max_depth=2), progress=False)
    direct = render(scene, dataclasses.replace(config, integrator=None), progress=False)
    assert (direct.stats["integrator"], path.stats["integrator"]) == ("direct", "path")
    np.testing.assert_allclose(path.image, direct.image, rtol=2e-6, atol=1e-7)


def test_ended_paths_stop_the_loop_and_live_ones_are_compacted(scene, monkeypatch):
    """At a finite max_depth far beyond where Russian roulette ends every path, the loop
    stops when the tile's paths have ended, and the live paths gathered into smaller
    batches give the image and per-depth layers of the uncompacted render (the same random
    numbers per sample, the power heuristic weighing the same pdfs), which is the
    closed form. With a trained selection (a pmf per pixel): the gathered paths carry
    their pixels to the pmf lookups."""
    from jaxmis.render import path

    config = dataclasses.replace(BASE, max_depth=40, **TRAINED_PAIRS)
    compactions = []
    compact = path._compact

    def counted(alive, paths, *, size):
        compactions.append(size)
        return compact(alive, paths, size=size)

    monkeypatch.setattr(path, "_compact", counted)
    compacted = render(scene, config, progress=False)
    monkeypatch.setattr(path, "COMPACT_MIN", 1 << 30)
    batch = len(compactions)
    whole = render(scene, config, progress=False)
    assert batch > 0 and len(compactions) == batch, compactions
    for r in (compacted, whole):
        assert r.stats["deepest_vertex"] < 39
    within(compacted.image.mean(-1), closed_form(40), "compacted image")
    for name in ("depth5", "depth7", "tail", "nonfinite"):
        np.testing.assert_allclose(compacted.layers[name], whole.layers[name], rtol=1e-6,
                                   atol=1e-9, err_msg=name)
    np.testing.assert_allclose(compacted.image, whole.image, rtol=1e-6)


def test_closed_form_bound_rejects_a_half_percent_bias(scene):
    """The furnace bound is not vacuous: the power heuristic's image scaled by 1 +- 0.5 %
    fails it."""
    r = render(scene, dataclasses.replace(BASE, max_depth=4), progress=False)
    for scale in (0.995, 1.005):
        with pytest.raises(AssertionError):
            within(scale * r.image.mean(-1), closed_form(4), "scaled")


@pytest.mark.parametrize("change,message", [
    ({"max_depth": 0}, "max_depth: expected -1 (no limit) or an integer in [1, "),
    ({"rr_depth": 0}, "rr_depth: expected an integer in [1, "),
    ({"integrator": "volpath"}, "integrator: expected"),
    ({"integrator": "direct", "max_depth": 3}, "max_depth: applies to integrator 'path' only"),
    ({"integrator": "direct", "optimal_depth": 1},
     "optimal_depth: applies to integrator 'path' only"),
    ({"integrator": "direct", "continuation": "bsdf"},
     "continuation: applies to integrator 'path' only"),
    ({"optimal_depth": 1}, "optimal_depth: applies to the strategies that weigh by alpha"),
    ({"continuation": "bsdf", "techniques": ("area",), "strategy": "single"},
     "continuation: 'bsdf' continues paths along the BSDF technique's sample"),
    ({"visibility": False}, "--no-visibility not supported yet"),
])
def test_unsupported_options_are_refused(scene, change, message):
    with pytest.raises(ValueError, match=None) as error:
        render(scene, dataclasses.replace(BASE, **change), progress=False)
    assert message in str(error.value)


def test_optimal_depth_switches_to_balance(scene):
    """`optimal_depth` K: the depths from K on are the balance heuristic's on the same
    samples (K = 0: the balance render, depth by depth), the first K the strategy's (K at
    least the number of depths: the plain optimal render)."""
    config = dataclasses.replace(BASE, max_depth=4)  # the kernels of the furnace test
    balance = render(scene, dataclasses.replace(config, strategy="balance"), progress=False)
    optimal = render(scene, dataclasses.replace(config, strategy="optimal"), progress=False)
    for k, expected in ((0, (balance,) * 3), (1, (optimal, balance, balance)),
                        (3, (optimal,) * 3), (7, (optimal,) * 3)):
        r = render(scene, dataclasses.replace(config, strategy="optimal", optimal_depth=k),
                   progress=False)
        assert r.stats["optimal_depth"] == k
        for v, reference in enumerate(expected):
            np.testing.assert_allclose(r.layers[f"depth{v}"], reference.layers[f"depth{v}"],
                                       rtol=1e-6, atol=1e-9, err_msg=f"K={k} depth {v}")
            assert (f"depth{v}.alpha" in r.layers) == (reference is optimal)
            assert ("solve_status" in r.stats["depths"][v]) == (reference is optimal)
        np.testing.assert_allclose(r.image, r.layers["emission"] + sum(
            r.layers[f"depth{v}"] for v in range(3)), rtol=1e-5)
    assert not np.allclose(balance.layers["depth1"], optimal.layers["depth1"], rtol=1e-4)


# the kernels of the furnace test with continuation 'bsdf' (64 passes per kernel call)
BSDF_CONTINUED = dataclasses.replace(BASE, strategy="optimal", max_depth=4,
                                     continuation="bsdf", layers=False)


def test_checkpoint_interrupt_and_resume(scene, tmp_path, monkeypatch):
    """Interrupted in its second kernel call, a path render's checkpoint holds the 64
    passes of the first; resuming completes it to the uninterrupted render's image; a resume
    with another max_depth, optimal_depth or continuation is refused."""
    from jaxmis import interrupt

    straight = render(scene, dataclasses.replace(BSDF_CONTINUED, spp=128), progress=False)
    ck = tmp_path / "ck.npz"
    check, calls = interrupt.check, []

    def interrupted():
        calls.append(None)
        if len(calls) == 2:
            raise KeyboardInterrupt
        check()

    monkeypatch.setattr(interrupt, "check", interrupted)
    with pytest.raises(KeyboardInterrupt):
        render(scene, dataclasses.replace(BSDF_CONTINUED, spp=128), progress=False,
               checkpoint=ck, checkpoint_seconds=np.inf)
    monkeypatch.setattr(interrupt, "check", check)
    resumed = render(scene, dataclasses.replace(BSDF_CONTINUED, spp=128), progress=False,
                     resume=ck)
    assert resumed.stats["resumed_from_spp"] == 64
    np.testing.assert_allclose(resumed.image, straight.image, rtol=1e-6, atol=1e-9)
    for change, what in (({"max_depth": 3}, "max_depth"), ({"optimal_depth": 1},
                         "optimal_depth"), ({"continuation": "fresh"}, "continuation"),
                         ({"integrator": "direct", "max_depth": None, "continuation": None},
                          "holds arrays unlike")):
        with pytest.raises(ValueError, match=what):
            render(scene, dataclasses.replace(BSDF_CONTINUED, spp=128, **change),
                   progress=False, resume=ck)


def test_time_budget(scene):
    """A time budget renders whole kernel calls (64 passes) until it is spent."""
    r = render(scene, dataclasses.replace(BSDF_CONTINUED, spp=None, time_budget=0.3),
               progress=False)
    assert r.stats["spp"] % 64 == 0 and r.stats["wall_seconds"] >= 0.3
    within(r.image.mean(-1), closed_form(4), "time-budgeted render")


def test_scene_file_path_integrator_is_honoured(scene, tmp_path):
    """`<integrator type="path">` with max_depth and rr_depth becomes the render's integrator
    unless the config names one; the command line's --integrator direct overrides it."""
    import json

    from jaxmis.cli import main
    from jaxmis.mitsuba import save_scene

    xml = tmp_path / "furnace.xml"
    save_scene(scene, xml)
    src = xml.read_text()
    assert src.count('<integrator type="direct"/>') == 1
    xml.write_text(src.replace('<integrator type="direct"/>', '<integrator type="path">'
                               '<integer name="max_depth" value="3"/><integer name="rr_depth" '
                               'value="2"/></integrator>'))
    out = tmp_path / "o.npy"
    args = ["render", str(xml), "--spp", "64", "--resolution", "12x12", "--quiet", "--out",
            str(out), "--techniques", "bsdf,area"]

    def sidecar():
        return json.loads(pathlib.Path(f"{out}.json").read_text())

    assert main(args) == 0
    stats = sidecar()
    assert (stats["integrator"], stats["max_depth"], stats["rr_depth"]) == ("path", 3, 2)
    within(np.load(out).mean(-1), closed_form(3), "the file's max_depth 3")
    exr = tmp_path / "o.exr"
    assert main([a if a != str(out) else str(exr) for a in args]
                + ["--layers", "--max-depth", "2"]) == 0
    import OpenEXR

    channels = OpenEXR.File(str(exr)).channels()
    assert {"depth0", "emission", "tail", "depth0.variance"} <= set(channels), sorted(channels)
    assert json.loads(pathlib.Path(f"{exr}.json").read_text())["max_depth"] == 2
    assert main(args + ["--integrator", "direct"]) == 0
    assert sidecar()["integrator"] == "direct"
    assert main(args + ["--integrator", "direct", "--max-depth", "3"]) == 2
    assert main(args + ["--max-depth", "0"]) == 2


MITSUBA_MEAN_Z = float(-scipy.stats.norm.ppf((1 - 0.99 ** (1 / 2)) / 2))
MITSUBA_BATCH_SPP = 64


@pytest.mark.parametrize("strategy", ["power", "optimal"])
def test_path_matches_mitsuba_path(strategy):
    from jaxmis.mitsuba import load_scene

    source = pathlib.Path(__file__).parent / "scenes" / "box_area_v3.xml"
    cached = np.load(pathlib.Path(__file__).parent / "data" / "path_box_area_v3_md4.npz")
    assert str(cached["scene_sha256"]) == io.file_sha256(source), (
        "box_area_v3.xml changed: rerun experiments/path_reference.py")
    ref = cached["batches"].astype(np.float64)
    scene = load_scene(source)
    config = RenderConfig(strategy=strategy, techniques=("bsdf", "area"),
                          spp=MITSUBA_BATCH_SPP, integrator="path", max_depth=4)
    jx = np.stack([np.asarray(render(scene, dataclasses.replace(config, seed=b),
                                     progress=False).image, np.float64)
                   for b in range(len(ref))])
    sigma, diff = mean_sigma(jx, ref), jx.mean() - ref.mean()
    what = (f"{strategy}: image mean {jx.mean():.6g} vs Mitsuba path {ref.mean():.6g} "
            f"({diff / ref.mean():+.3%}, {diff / sigma:+.1f} sigma)")
    assert abs(diff) < MITSUBA_MEAN_Z * sigma and abs(diff) < 0.003 * ref.mean(), what
    assert_blocks_match(f"box_area_v3 path {strategy}", jx, ref)
