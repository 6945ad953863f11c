"""Property-based tests of every input path: 1D problems (valid ones against scipy quadrature,
mutated ones refused with `ProblemError` or finite), mutated scene files (a scene with finite
numbers, or a `ValueError` naming the file) and random command-line options (accepted, or exit
status 2 with one line); some mutated scenes and options go all the way through a render of
a tiny film (a finite image, or a one-line refusal). Bounded and derandomized, with
hypothesis pinned (pyproject.toml, checked here) so every machine draws the same examples;
`--hypothesis-show-statistics` counts the cases."""

import copy
import dataclasses
import math
import pathlib
import shutil
import tempfile
import warnings
import xml.etree.ElementTree as ET
from unittest import mock

import hypothesis
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from scipy import integrate

from jaxmis import toy
from jaxmis.cli import main
from jaxmis.estimators import STRATEGIES, strategy_options
from jaxmis.mitsuba import SceneFileWarning, load_scene

ROOT = pathlib.Path(__file__).parent.parent
SCENES = pathlib.Path(__file__).parent / "scenes"
TOY = ROOT / "experiments" / "toy_far.json"
FUZZ = settings(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def test_hypothesis_is_the_pinned_version():
    """The examples below depend on hypothesis's version: the installed one is the pin."""
    pin = [line for line in (ROOT / "pyproject.toml").read_text().splitlines()
           if "hypothesis==" in line]
    assert pin and f"hypothesis=={hypothesis.__version__}" in pin[0], (
        hypothesis.__version__, pin)

# --------------------------------------------------------------------------- 1D problems


@st.composite
def problems(draw):
    """A valid problem with a fixed layout (2 Gaussian terms and a constant; a Gaussian, a
    uniform and a mixture technique), so the jitted quadrature compiles once."""
    a = draw(st.floats(-50, 50))
    width = 10 ** draw(st.floats(-1, 2))
    b = a + width
    scale = st.floats(0.02, 1).map(lambda s: s * width)

    def inside(lo=0.0, hi=1.0):
        return st.floats(lo, hi).map(lambda t: a + t * width)

    def gaussian():
        return st.fixed_dictionaries(
            {"kind": st.just("gaussian"), "mean": inside(), "std": st.floats(0.05, 1).map(
                lambda s: s * width)})

    @st.composite
    def uniform(draw):
        lo, hi = sorted(draw(st.lists(st.floats(0, 1), min_size=2, max_size=2)))
        hi = min(lo + max(hi - lo, 0.05), 1.0)
        lo = hi - max(hi - lo, 0.05)
        return {"kind": "uniform", "low": a + lo * width, "high": a + hi * width}

    w = draw(st.floats(0.05, 0.95))
    terms = [{"kind": "gaussian", "mean": draw(inside(-0.2, 1.2)), "std": draw(scale),
              "weight": draw(st.floats(-2, 2))} for _ in range(2)]
    techniques = [draw(gaussian()), draw(uniform()),
                  {"kind": "mixture", "weights": [w, 1 - w],
                   "components": [draw(gaussian()), draw(uniform())]}]
    return {"domain": [a, b],
            "integrand": {"terms": [*terms, {"kind": "constant",
                                             "value": draw(st.floats(0, 0.5))}]},
            "techniques": [{"name": f"p{i}", "density": d} for i, d in enumerate(techniques)],
            "counts": [1, 1, 1]}


_f = jax.jit(lambda p, x: p.f(x))
_pdfs = jax.jit(lambda p, x: p.pdfs(x))


def _breakpoints(data):
    a, b = data["domain"]
    values = [t.get("mean", a) for t in data["integrand"]["terms"]]
    for t in data["techniques"]:
        d = t["density"]
        for c in d.get("components", [d]):
            values += [c.get("mean", a), c.get("low", a), c.get("high", b)]
    return sorted({v for v in values if a < v < b})


@settings(FUZZ, max_examples=25)
@given(problems())
def test_valid_problems_match_scipy(data):
    """F (closed form), the densities' normalization and the exact A, b agree with scipy's
    adaptive quadrature to 1e-7 of their scale; every exact variance is finite."""
    problem = toy.parse_problem(data)
    (a, b), points = data["domain"], _breakpoints(data)
    f = lambda x: float(_f(problem, jnp.asarray(x)))  # noqa: E731
    p = lambda x: np.asarray(_pdfs(problem, jnp.asarray(x)))  # noqa: E731
    quad = integrate.quad(f, a, b, points=points, limit=400, epsabs=0, epsrel=1e-12)[0]
    scale = sum(abs(t.get("weight", t.get("value", 0)) * (b - a if "value" in t else 1))
                for t in data["integrand"]["terms"])
    assert abs(float(toy.integral(problem)) - quad) <= 1e-7 * scale
    counts = np.asarray(problem.counts, float)

    def moments(x):  # [densities, A's rows]
        q = p(x)
        return np.concatenate([q, np.outer(q, q).ravel() / max(q @ counts, 1e-300)])

    m = integrate.quad_vec(moments, a, b, points=points, epsabs=1e-12, epsrel=1e-10)[0]
    np.testing.assert_allclose(m[:3], 1.0, atol=1e-7)
    A_q = m[3:].reshape(3, 3)
    A, _ = toy.exact_system(problem)
    np.testing.assert_allclose(A, A_q, atol=1e-7 * np.abs(A_q).max())
    exact = toy.exact_variances(problem)
    variance = np.array([float(v) for v in exact.variance.values()])
    assert np.all(np.isfinite(variance)) and np.all(variance >= -1e-9 * scale**2), variance
    assert np.isfinite(float(exact.integral))


BAD_VALUES = [math.nan, math.inf, -math.inf, 10**400, None, True, "3", [], {}]
ODD_VALUES = [-1.0, 0.0, 1e308, -1e308, 1e-320, 5e-324, 2**60]


def _paths(node, path=()):
    yield path
    items = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else ()
    for key, child in items:
        yield from _paths(child, (*path, key))


@settings(FUZZ, max_examples=150)
@given(problems(), st.integers(0, 10**6), st.sampled_from(
    ["bad", "odd", "delete", "unknown", "empty", "inverted", "huge", "narrow"]),
    st.integers(0, len(BAD_VALUES) * len(ODD_VALUES)))
def test_mutated_problems(data, where, how, pick):
    """A mutation is refused with `ProblemError`, or the problem gives finite results; a
    non-finite or ill-typed value, an empty list, an inverted, overflowing or unresolvable
    domain is always refused."""
    data = copy.deepcopy(data)
    paths = [p for p in _paths(data) if p]
    path = paths[where % len(paths)]
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    a, b = data["domain"]
    must_refuse = path[-1] not in ("name", "description") or len(path) > 1
    if how == "bad":
        parent[path[-1]] = BAD_VALUES[pick % len(BAD_VALUES)]
    elif how == "odd":
        parent[path[-1]] = ODD_VALUES[pick % len(ODD_VALUES)]
        must_refuse = False
    elif how == "delete":
        if isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent.pop(path[-1])
        must_refuse = isinstance(parent, dict) and path[-1] not in ("low", "high")
    elif how == "unknown":
        target = parent[path[-1]] if isinstance(parent[path[-1]], dict) else data
        target["extra"] = 1
    elif how == "empty":
        key = ("domain", "techniques", "counts")[pick % 3]
        data[key] = []
    elif how == "inverted":
        data["domain"] = [b, a]
    elif how == "huge":
        data["domain"] = [-1e308, 1e308] if pick % 2 else [a, a + 1e200]
    else:
        data["domain"] = [1e12, 1e12 + 1e-4]
    try:
        problem = toy.parse_problem(data)
    except toy.ProblemError as error:
        event("refused")
        assert str(error).split(":")[0], error
        return
    event("accepted")
    assert not must_refuse, f"accepted {how} at {path}: {data}"
    lo, hi = problem.domain
    x = jnp.linspace(lo, hi, 257)
    assert np.all(np.isfinite(problem.f(x))) and np.all(np.isfinite(problem.pdfs(x)))
    assert np.all(np.asarray(problem.pdfs(x)) >= 0)
    exact = toy.exact_variances(problem)
    assert np.isfinite(float(exact.integral))
    assert not any(np.isnan(float(v)) for v in exact.variance.values()), exact.variance


# --------------------------------------------------------------------------- scene files

SCENE_FILES = sorted(p.name for p in SCENES.glob("*.xml"))
NUMBERS = ["nan", "inf", "-inf", "-1", "0", "1e300", "-1e300", "1e-300", "abc", "", "1 2",
           "1e19", "3.5", "2147483648"]
NAMES = ["nope", "diffuse", "area", "rectangle", "dielectric", "point", "white", "light"]


def _numbers(value):
    """Every float in a scene (dataclasses, tuples, arrays)."""
    if dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):
            yield from _numbers(getattr(value, f.name))
    elif isinstance(value, tuple | list):
        for v in value:
            yield from _numbers(v)
    elif isinstance(value, np.ndarray) and value.dtype.kind == "f":
        yield from value.ravel().tolist()
    elif isinstance(value, float | int) and not isinstance(value, bool):
        yield float(value)


def _mutate(root, where, how, pick):
    elements = list(root.iter())
    el = elements[where % len(elements)]
    parents = {c: p for p in root.iter() for c in p}
    attrs = sorted(el.attrib)
    attr = attrs[pick % len(attrs)] if attrs else None
    if how == "delete_attr" and attr:
        del el.attrib[attr]
    elif how == "number" and attr:
        el.set(attr, NUMBERS[pick % len(NUMBERS)])
    elif how == "name" and attr:
        el.set(attr, NAMES[pick % len(NAMES)])
    elif how == "duplicate_attr" and attr:  # as a second element carrying it
        copy_ = ET.Element(el.tag, {attr: el.get(attr)})
        (parents.get(el, root)).append(copy_)
    elif how == "delete_element" and el in parents:
        parents[el].remove(el)
    elif how == "duplicate_element" and el in parents:
        parents[el].append(copy.deepcopy(el))
    elif how == "retag":
        el.tag = ["float", "rgb", "shape", "bsdf", "ref", "include", "emitter"][pick % 7]


MUTATIONS = ["delete_attr", "number", "name", "duplicate_attr", "delete_element",
             "duplicate_element", "retag"]


def _load_mutated(folder: pathlib.Path, name, where, how, pick):
    """The shipped scene `name` mutated, written to `folder` with the other scene files, and
    loaded: the scene, or the loader's ValueError (checked to name a file in `folder`)."""
    for p in SCENES.iterdir():
        if p.is_file():
            shutil.copy(p, folder / p.name)
    tree = ET.parse(SCENES / name)
    _mutate(tree.getroot(), where, how, pick)
    tree.write(folder / name)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SceneFileWarning)
            return load_scene(folder / name)
    except ValueError as error:
        assert str(folder) in str(error), error
        return error


@settings(FUZZ, max_examples=600)
@given(st.sampled_from(SCENE_FILES), st.integers(0, 10**6), st.sampled_from(MUTATIONS),
       st.integers(0, 10**6))
def test_mutated_scene_files(name, where, how, pick):
    """A mutated shipped scene loads to a scene with finite numbers, or raises a ValueError
    naming a file of the scene."""
    with tempfile.TemporaryDirectory() as folder:
        scene = _load_mutated(pathlib.Path(folder), name, where, how, pick)
        if isinstance(scene, ValueError):
            event("refused")
            return
        event("loaded")
        numbers = np.array(list(_numbers(scene)))
        assert np.all(np.isfinite(numbers)), scene


@settings(FUZZ, max_examples=3)
@given(st.sampled_from(SCENE_FILES), st.integers(0, 10**6), st.sampled_from(MUTATIONS),
       st.integers(0, 10**6))
def test_mutated_scenes_render(name, where, how, pick):
    """A mutated scene that loads renders (4 x 3 pixels, 2 passes, bsdf + area, the power
    heuristic; 3 examples, each compiles its kernels) to a finite image with its stats, or
    is refused with a ValueError (no lights, point lights only, ...): never another
    exception. Only loading scenes count as
    examples (`assume`), so every example renders."""
    from jaxmis.render.render import RenderConfig, render

    with tempfile.TemporaryDirectory() as folder:
        scene = _load_mutated(pathlib.Path(folder), name, where, how, pick)
        assume(not isinstance(scene, ValueError))
        config = RenderConfig(strategy="power", techniques="bsdf,area", spp=2,
                              resolution=(4, 3), layers=True)
        try:
            result = render(scene, config, progress=False)
        except ValueError as error:
            event("render refused")
            assert str(error), error
            return
    event("rendered")
    assert result.image.shape == (3, 4, 3) and np.all(np.isfinite(result.image))
    assert result.stats["spp"] == 2


# --------------------------------------------------------------------------- command line

JUNK = st.one_of(
    st.integers().map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "nan", "-inf", "1e400", "abc", "0x10", "1_000", " 2 ", "\u0663",
                     "-0", "-1", "0", "1e-320", "3x", "x3", "4x4x4"]),
    st.text(max_size=6))
COUNT = st.integers(-2, 9).map(str)
POSITIVE = st.floats(1e-3, 10).map(repr)
FRACTION = st.floats(-0.1, 1.1).map(repr)
OPTIONS = {
    "render": {
        "--strategy": st.sampled_from(["power", "balance", "cutoff", "fan", "optimal",
                                       "optimal-trained", "single", "best"]),
        "--techniques": st.sampled_from(["bsdf", "bsdf,spherical", "area,parallel", "bsdf,x",
                                         ",", "spherical,spherical"]),
        "--light-selection": st.sampled_from(["uniform", "power", "all", "none"]),
        "--spp": COUNT, "--time": POSITIVE, "--seed": COUNT,
        "--resolution": st.sampled_from(["4x4", "1x3", "0x4", "4X2", "70000x1", "8"]),
        "--beta": POSITIVE, "--cutoff": FRACTION,
        "--ab-heuristic": st.sampled_from(["balance", "power", "cutoff"]),
        "--update": COUNT, "--train-spp": COUNT, "--fan-batch": COUNT, "--ridge": POSITIVE,
        "--out": st.sampled_from(["y.png", "y.EXR", "y.jpg", "sub/y.npy", ".", "y"]),
    },
    "toy": {
        "--power-beta": POSITIVE, "--cutoff": FRACTION, "--seed": COUNT,
        "--json": st.sampled_from(["r.json", "sub/r.json", ".", ""]),
        "--repetitions": COUNT, "--iterations": COUNT, "--update": COUNT, "--ridge": POSITIVE,
    },
}


def options(command):
    """Up to 4 distinct options, each a plausible value or junk."""
    table = OPTIONS[command]
    keys = st.lists(st.sampled_from(sorted(table)), unique=True, max_size=4)
    return keys.flatmap(lambda ks: st.tuples(*(st.one_of(table[k], JUNK) for k in ks)).map(
        lambda vs: [f"{k}={v}" for k, v in zip(ks, vs)]))


class _Accepted(Exception):
    pass


def _accept(*args, **kwargs):
    raise _Accepted


def _check_cli(argv, patch, capsys):
    with mock.patch(patch, _accept):
        try:
            status = main(argv)
        except _Accepted:
            event("accepted")
            return
    event("refused")
    err = capsys.readouterr().err.splitlines()
    assert status == 2 and len(err) == 1 and "Traceback" not in err[0], (argv, status, err)


@settings(FUZZ, max_examples=300, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=options("render"))
def test_render_options_fuzz(argv, tmp_path, capsys):
    """Random `jaxmis render` options: accepted (the render is stubbed), or refused with
    status 2 and one line."""
    _check_cli(["render", "veach", "--out", "x.npy", *argv], "jaxmis.render.command.render",
               capsys)
    assert list(tmp_path.iterdir()) == []


# options of a real render of a tiny film: a strategy and valid values of its own options
# and the common ones (the options test above has the junk), small counts, no time budget;
# a combination may still be refused (spp not a multiple of the fan batch, ...)
SMALL = st.integers(1, 3).map(str)
STRATEGY_VALUES = {"beta": ("--beta", POSITIVE), "cutoff": ("--cutoff", st.floats(0.01, 1).map(
    repr)), "ab": ("--ab-heuristic", st.sampled_from(["balance", "power"])),
    "update": ("--update", SMALL), "train": ("--train-spp", SMALL),
    "batch": ("--fan-batch", SMALL), "ridge": ("--ridge", POSITIVE)}
COMMON_VALUES = {  # small technique sets: each example compiles its kernels
    "--techniques": st.sampled_from(["bsdf,spherical", "area", "bsdf,parallel"]),
    "--light-selection": st.sampled_from(["uniform", "power"]),
    "--seed": st.integers(0, 2**63 - 1).map(str)}


@st.composite
def render_options(draw):
    strategy = draw(st.sampled_from([s for s in STRATEGIES if s != "single"]))
    table = COMMON_VALUES | dict(STRATEGY_VALUES[k] for k in strategy_options(strategy)
                                 if k in STRATEGY_VALUES)
    keys = draw(st.lists(st.sampled_from(sorted(table)), unique=True, max_size=3))
    return [f"--strategy={strategy}", *(f"{k}={draw(table[k])}" for k in keys)]


@settings(FUZZ, max_examples=2, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=render_options())
def test_render_options_render(argv, capsys):
    """Random `jaxmis render` options on `veach` at 3 x 2 pixels and 4 passes, rendered for
    real (2 examples, each compiles its kernels): status 0 with the image and its sidecar,
    or status 2 with one line and no file."""
    with tempfile.TemporaryDirectory() as folder:
        out = pathlib.Path(folder) / "out" / "y.npy"
        status = main(["render", "veach", "--resolution", "3x2", "--spp", "4", "--quiet",
                       "--out", str(out), *argv])
        err = capsys.readouterr().err.splitlines()
        if status == 0:
            event("rendered")
            image = np.load(out)
            assert image.shape == (2, 3, 3) and np.all(np.isfinite(image)), argv
            assert (out.parent / "y.npy.json").exists()
        else:
            event("refused")
            assert status == 2 and len(err) == 1 and "Traceback" not in err[0], (argv, err)
            assert not out.parent.exists() or list(out.parent.iterdir()) == [], argv


@settings(FUZZ, max_examples=200, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=options("toy"))
def test_toy_options_fuzz(argv, tmp_path, capsys):
    """Random `jaxmis toy` options: accepted (the study is stubbed), or status 2, one line."""
    _check_cli(["toy", str(TOY), *argv], "jaxmis.toy.report", capsys)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # relative --out/--json values land here
