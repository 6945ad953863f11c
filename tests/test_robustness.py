"""Robustness (issue 24): checkpoints that a crash or an edit cannot make lie, interrupts that
always end the run, a full disk and oversized toy problems refused with one line, layers that
overflow reported.

Renders use the 8x8 scenes of tests/render_helpers.py; the interrupt tests run the command
line in subprocesses and send it real signals.
"""

import dataclasses
import errno
import gc
import json
import math
import os
import pathlib
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
import render_helpers as H

from jaxmis import cli, interrupt, io, toy
from jaxmis.render import bsdf as B
from jaxmis.render import command
from jaxmis.render import render as R
from jaxmis.render.render import RenderConfig, render

ROOT = pathlib.Path(__file__).parent.parent
CK_CFG = RenderConfig(strategy="optimal", techniques=("bsdf", "spherical"), seed=3)


def cli_run(capsys, argv):
    """`cli.main(argv)`'s status and its stderr lines."""
    status = cli.main([str(a) for a in argv])
    return status, capsys.readouterr().err.splitlines()


# --------------------------------------------------------------------------- checkpoints


@pytest.fixture
def checkpoint(tmp_path):
    """A checkpoint of 4 passes of the sphere scene, at tmp_path / 'ck.npz'."""
    ck = tmp_path / "ck.npz"
    render(H.sphere_scene(), dataclasses.replace(CK_CFG, spp=4), progress=False, checkpoint=ck)
    return ck


def resume(ck, spp=8):
    return render(H.sphere_scene(), dataclasses.replace(CK_CFG, spp=spp), progress=False,
                  resume=ck)


def test_crash_between_checkpoint_renames(checkpoint, monkeypatch):
    """The process dies after the checkpoint's npz (8 passes) replaced the old one but before
    its sidecar (4 passes) did: resuming refuses the pair (it used to take the sidecar's count
    with the new state: a wrong image under the right label)."""
    replace = os.replace

    def crash_at_sidecar(src, dst):
        if str(dst).endswith("ck.npz.json"):
            raise SystemExit("killed between the renames")
        replace(src, dst)

    monkeypatch.setattr(os, "replace", crash_at_sidecar)
    with pytest.raises(SystemExit):
        render(H.sphere_scene(), dataclasses.replace(CK_CFG, spp=8), progress=False,
               checkpoint=checkpoint, checkpoint_seconds=math.inf)
    monkeypatch.setattr(os, "replace", replace)
    assert json.loads(checkpoint.with_name("ck.npz.json").read_text())["passes"] == 4
    with pytest.raises(ValueError, match=rf"resume: {checkpoint} and ck.npz.json are not from "
                       r"the same checkpoint \(4 passes in ck.npz.json, 8 in ck.npz"):
        resume(checkpoint, spp=12)


def test_edited_checkpoints_refused(checkpoint):
    sidecar = checkpoint.with_name("ck.npz.json")
    meta = json.loads(sidecar.read_text())
    sidecar.write_text(json.dumps(meta | {"passes": 3}))
    with pytest.raises(ValueError, match=f"resume: {checkpoint} and ck.npz.json are not from"):
        resume(checkpoint)
    # the count edited in both halves (the npz rewritten): the digest no longer matches
    with np.load(checkpoint) as npz:
        arrays = {k: npz[k] for k in npz.files}
    stamp = json.loads(arrays["checkpoint"].tobytes()) | {"passes": 3}
    arrays["checkpoint"] = np.frombuffer(json.dumps(stamp).encode(), np.uint8)
    np.savez(checkpoint, **arrays)
    sidecar.write_text(json.dumps(meta | {"passes": 3}))
    with pytest.raises(ValueError, match=f"resume: {checkpoint} has been altered"):
        resume(checkpoint)
    # an edited array
    stamp["passes"] = 4
    arrays["checkpoint"] = np.frombuffer(json.dumps(stamp).encode(), np.uint8)
    arrays["arr_0"] = arrays["arr_0"] * 2
    np.savez(checkpoint, **arrays)
    sidecar.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=f"resume: {checkpoint} has been altered"):
        resume(checkpoint)


@pytest.mark.parametrize("content, expected", [
    (b"garbage\x00" * 100, "is not a jaxmis checkpoint"),
    (b"PK\x03\x04garbage", "is not a readable jaxmis checkpoint: "),
    ("npz", "is not a jaxmis checkpoint"),
    ("npy", "is not a jaxmis checkpoint"),
    ("bad sidecar", "is not a readable jaxmis checkpoint"),
])
def test_foreign_files_refused_as_checkpoints(checkpoint, content, expected):
    if content == "npz":
        np.savez(checkpoint, np.zeros(3))
    elif content == "npy":
        with open(checkpoint, "wb") as file:
            np.save(file, np.zeros(3))
    elif content == "bad sidecar":
        checkpoint.with_name("ck.npz.json").write_text("[1, 2")
    else:
        checkpoint.write_bytes(content)
    with pytest.raises(ValueError, match=f"resume: {checkpoint} {expected}"):
        resume(checkpoint)


@pytest.mark.parametrize("options, clash", [
    (["--checkpoint", "out.npy"], "--checkpoint out.npy: its file out.npy is also --out"),
    (["--checkpoint", "out.npy.json"],
     "--checkpoint out.npy.json: its file out.npy.json is also --out's sidecar"),
    (["--checkpoint", "./out.npy.layers.npz"], "its file out.npy.layers.npz is also --out's "
     "layers"),
    (["--checkpoint", "ck", "--resume", "out.npy.json"],
     "--resume out.npy.json: its file out.npy.json is also --out's sidecar"),
    (["--checkpoint", "ck", "--resume", "ck"], None),  # resuming what is checkpointed: fine
])
def test_checkpoint_colliding_with_outputs(tmp_path, capsys, monkeypatch, options, clash):
    """Refused before any work (the scene is never loaded), one line, status 2."""
    def no_work(*args):
        raise AssertionError("the render started")

    monkeypatch.setattr(command, "load_any_scene", no_work)
    monkeypatch.chdir(tmp_path)
    argv = ["render", "sphere", "--quiet", *options, "--out", "out.npy"]
    if clash is None:
        with pytest.raises(AssertionError, match="the render started"):
            cli.main(argv)
        return
    status, err = cli_run(capsys, argv)
    assert status == 2 and len(err) == 1 and clash in err[0], err
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- interrupts


def test_signal_in_a_swallowing_callback_still_stops(tmp_path, capsys, monkeypatch):
    """SIGTERM handled while Python runs a gc callback (as JAX's `_xla_gc_callback`), where an
    exception raised by the handler is printed and dropped: the run still ends with 143 and
    writes nothing (it used to finish and write its output, status 0)."""
    out = tmp_path / "out.json"

    def signal_in_gc(phase, info):
        if phase == "start":
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):  # the handler runs here, inside the callback
                time.sleep(0.001)

    def fake_toy(args):
        gc.callbacks.append(signal_in_gc)
        try:
            gc.collect()
        finally:
            gc.callbacks.remove(signal_in_gc)
        io.write_json(out, {"result": 1})
        return 0

    monkeypatch.setattr(cli, "_run_toy", fake_toy)
    monkeypatch.setattr(interrupt, "GRACE_SECONDS", 600.0)  # no watchdog exit of this worker
    status, err = cli_run(capsys, ["toy", "problem.json"])
    assert status == 143 and err[-1] == "jaxmis toy: interrupted (SIGTERM)", err
    assert not out.exists() and list(tmp_path.iterdir()) == []
    assert interrupt.received() is None  # the next run in this process starts clean


def test_sigterm_mid_render_checkpoints_and_resumes(tmp_path, monkeypatch):
    """A real SIGTERM after the 2nd of 8 passes (4 tiles, one pass per kernel call): the
    handler only records it, the loop stops at its next check, the checkpoint holds the 2
    passes every tile finished, and resuming gives the uninterrupted render's image."""
    config = dataclasses.replace(CK_CFG, spp=8, tile_pixels=16)
    straight = render(H.sphere_scene(), config, progress=False)
    ck = tmp_path / "ck.npz"
    run = R.Pipeline.run

    def signalled(self, first, count):
        for i, res in enumerate(run(self, first, count)):
            if i == 2 * 4 + 1:
                os.kill(os.getpid(), signal.SIGTERM)
            yield res

    monkeypatch.setattr(R.Pipeline, "run", signalled)
    monkeypatch.setattr(interrupt, "GRACE_SECONDS", 600.0)  # no watchdog exit of this worker
    with pytest.raises(interrupt.Interrupted), interrupt.interruptible("render"):
        render(H.sphere_scene(), config, progress=False, checkpoint=ck,
               checkpoint_seconds=math.inf)
    monkeypatch.setattr(R.Pipeline, "run", run)
    assert json.loads((tmp_path / "ck.npz.json").read_text())["passes"] == 2
    resumed = render(H.sphere_scene(), config, progress=False, resume=ck)
    assert resumed.stats["resumed_from_spp"] == 2
    np.testing.assert_allclose(resumed.image, straight.image, rtol=1e-6, atol=1e-9)


STUCK = """
import sys, time
from jaxmis import interrupt, io
interrupt.GRACE_SECONDS = float(sys.argv[1])
with interrupt.interruptible("stuck"), io.atomic_paths(sys.argv[2]) as (tmp,):
    tmp.write_text("partial")
    print("ready", flush=True)
    time.sleep(60)  # never checks: as a compile, the watchdog must end it
"""


@pytest.mark.parametrize("grace, signals", [(0.5, 1), (60.0, 2)])
def test_watchdog_ends_a_stuck_run(tmp_path, grace, signals):
    """A run that never reaches a check ends `grace` s after the signal, or at once at a
    second one: one line, 143, its atomic write's temporary removed."""
    proc = subprocess.Popen([sys.executable, "-c", STUCK, str(grace), str(tmp_path / "out")],
                            env={**os.environ, "PYTHONPATH": str(ROOT)},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline() == b"ready\n"
    assert len(list(tmp_path.iterdir())) == 1  # the temporary
    start = time.perf_counter()
    for _ in range(signals):
        proc.send_signal(signal.SIGTERM)
        time.sleep(0.2)
    assert_interrupted(proc, "stuck", signal.SIGTERM, within=10)
    assert time.perf_counter() - start < min(grace, 1.0) + 2.0
    assert list(tmp_path.iterdir()) == []


def jaxmis(*argv, cache, **kwargs):
    """`python -m jaxmis ARGV` with the compilation cache in `cache` (empty: compile)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu",
           "JAXMIS_COMPILATION_CACHE": str(cache)}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    return subprocess.Popen([sys.executable, "-m", "jaxmis", *map(str, argv)], env=env,
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, **kwargs)


def assert_interrupted(proc, command_name, signum, within):
    """`proc` ends within `within` s with 128 + signum, its last line saying so."""
    try:
        _, err = proc.communicate(timeout=within)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        pytest.fail(f"still running {within} s after the signal: {err[-3000:]!r}")
    err = err.decode()
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.strip()]
    assert proc.returncode == 128 + signum, err[-3000:]
    assert lines[-1] == f"jaxmis {command_name}: interrupted ({signal.Signals(signum).name})"
    assert "Traceback" not in err and "Exception ignored" not in err, err[-3000:]


@pytest.mark.parametrize("delay", [1.5, 3.0, 4.5])
def test_sigterm_during_first_compile(tmp_path, delay):
    """SIGTERM while a render compiles its kernels for the first time (an empty compilation
    cache): 143, one line, nothing written (it used to crash now and then, or to finish and
    write its output)."""
    out = tmp_path / "out" / "x.npy"
    proc = jaxmis("render", "veach", "--resolution", "8x8", "--spp", "4", "--layers",
                  "--quiet", "--out", out, cache=tmp_path / "cache")
    time.sleep(delay)
    proc.send_signal(signal.SIGTERM)
    assert_interrupted(proc, "render", signal.SIGTERM, within=interrupt.GRACE_SECONDS + 8)
    assert not out.parent.exists() or list(out.parent.iterdir()) == []


def test_toy_stops_when_interrupted(tmp_path):
    """`jaxmis toy` with 12 techniques (a minute of compiling), SIGTERM after 5 s: it ends
    within seconds (it used to say "interrupted" and run on for minutes)."""
    problem = tmp_path / "many.json"
    problem.write_text(json.dumps(many_techniques(12)))
    out = tmp_path / "out.json"
    proc = jaxmis("toy", problem, "--repetitions", 100, "--no-progress", "--json", out,
                  cache=tmp_path / "cache")
    time.sleep(5)
    proc.send_signal(signal.SIGTERM)
    start = time.perf_counter()
    assert_interrupted(proc, "toy", signal.SIGTERM, within=interrupt.GRACE_SECONDS + 8)
    assert time.perf_counter() - start < interrupt.GRACE_SECONDS + 8
    assert [p.name for p in tmp_path.iterdir() if p.name != "cache"] == ["many.json"]


# --------------------------------------------------------------------------- limits


def many_techniques(n, count=1):
    return {"domain": [0, 10],
            "integrand": {"terms": [{"kind": "gaussian", "mean": 3, "std": 0.8, "weight": 1}]},
            "techniques": [{"name": f"p{i}", "density": {"kind": "gaussian", "mean": 10 * i / n,
                                                         "std": 1}} for i in range(n)],
            "counts": [count] * n}


def test_toy_technique_cap_and_memory(tmp_path, capsys, monkeypatch):
    """Too many techniques, or counts whose arrays would not fit: refused before any work
    (100 techniques compiled for minutes; counts of 1e6 died out of memory after 29 s)."""
    monkeypatch.setattr(toy, "exact_variances", None)  # any work would fail
    for data, expected in [
        (many_techniques(100), f"techniques: expected 1 to {toy.MAX_TECHNIQUES} techniques, "
         "got 100"),
        (many_techniques(3, 10**6), "counts: 3000000 samples per iteration (32 iterations, "
         "3 techniques) would need about"),
    ]:
        path = tmp_path / "p.json"
        path.write_text(json.dumps(data))
        status, err = cli_run(capsys, ["toy", path, "--no-progress"])
        assert status == 2 and len(err) == 1 and expected in err[0], err


def test_toy_study_chunks_to_fit_memory(monkeypatch):
    """A study whose repetitions do not fit at once runs them in smaller chunks: the same
    result (repetition r always uses the r-th key)."""
    problem = toy.parse_problem(many_techniques(2, 50))
    exact = toy.exact_variances(problem)
    whole = toy.empirical_study(problem, jax.random.key(1), 40, iterations=4, exact=exact,
                                progress=False)
    monkeypatch.setattr(toy, "memory_budget",
                        lambda: 15 * toy.repetition_bytes(problem.counts, 4))
    chunks = []
    study_chunk = toy._study_chunk
    monkeypatch.setattr(toy, "_study_chunk",
                        lambda p, keys, *a: chunks.append(len(keys)) or study_chunk(p, keys, *a))
    chunked = toy.empirical_study(problem, jax.random.key(1), 40, iterations=4, exact=exact,
                                  progress=False)
    assert chunks == [15, 15, 15]
    for name in whole:
        assert chunked[name]["mean"] == pytest.approx(whole[name]["mean"], rel=1e-12), name


@pytest.fixture
def full_disk(tmp_path):
    """A 64 KiB tmpfs, filled up (needs root and mount(8); else the test is skipped)."""
    folder = tmp_path / "full"
    folder.mkdir()
    try:
        mount = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs",
                                str(folder)], capture_output=True, text=True)
    except FileNotFoundError:
        pytest.skip("no mount(8) to make a small full filesystem")
    if mount.returncode:
        pytest.skip(f"cannot mount a small tmpfs (root needed): {mount.stderr.strip()}")
    try:
        with open(folder / "filler", "wb", buffering=0) as file:
            with pytest.raises(OSError):
                while True:
                    file.write(b"\0" * 512)
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


@pytest.mark.parametrize("suffix", [".exr", ".npy", ".png"])
def test_render_to_full_disk(full_disk, capsys, monkeypatch, suffix):
    """One line naming the file, status 2, no partial file (.exr used to end in a
    RuntimeError traceback, .npy in "12288 requested and 992 written")."""
    monkeypatch.setattr(command, "load_any_scene", lambda *args: H.sphere_scene())
    out = full_disk / f"x{suffix}"
    status, err = cli_run(capsys, ["render", "sphere", "--spp", "1", "--quiet", "--layers",
                                   "--out", out])
    assert (status, err) == (2, [f"jaxmis render: cannot write {out}: No space left on "
                                 "device"])
    assert [p.name for p in full_disk.iterdir()] == ["filler"]


def test_render_enospc_injected(tmp_path, capsys, monkeypatch):
    """The same without root: every write through `io.Stream` fails with ENOSPC."""
    def full(self, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(command, "load_any_scene", lambda *args: H.sphere_scene())
    monkeypatch.setattr(io.Stream, "write", full)
    out = tmp_path / "x.exr"
    status, err = cli_run(capsys, ["render", "sphere", "--spp", "1", "--quiet", "--out", out])
    assert (status, err) == (2, [f"jaxmis render: cannot write {out}: No space left on "
                                 "device"])
    assert list(tmp_path.iterdir()) == []


def test_toy_json_to_full_disk(full_disk, capsys):
    problem = ROOT / "experiments" / "toy_far.json"
    out = full_disk / "toy.json"
    status, err = cli_run(capsys, ["toy", problem, "--repetitions", 2, "--iterations", 2,
                                   "--no-progress", "--json", out])
    assert (status, err) == (2, [f"jaxmis toy: cannot write {out}: No space left on device"])
    assert [p.name for p in full_disk.iterdir()] == ["filler"]


def test_overflowing_layers_reported():
    """Radiance 1e17 on a near-mirror conductor in float32 (as the command line renders):
    finite samples and image, but the optimal strategy's second moments overflow. The
    variance layer's non-finite pixels are counted and warned of (they used to be reported
    nowhere: `nonfinite_samples` 0)."""
    lights = [(center, half, 1e17) for center, half, _ in H.RECT_LIGHTS]
    scene = H.rect_scene(lights, plane_material=B.rough_conductor(alpha=0.001))
    with jax.enable_x64(False):
        res = render(scene, RenderConfig(strategy="optimal", spp=8, layers=True),
                     progress=False)
    assert res.image.dtype == np.float32 and np.all(np.isfinite(res.image))
    assert res.stats["nonfinite_samples"] == 0
    bad = int(np.sum(~np.isfinite(res.layers["variance"]).all(axis=-1)))
    assert bad > 0
    assert res.stats["nonfinite_layers"] == {"variance": bad}
    assert f"the variance layer is non-finite in {bad} pixels" in res.stats["warning"]
