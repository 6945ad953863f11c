"""Sweeps: many renders described as tasks, run in this process or on a Dask distributed
cluster, resumable.

A `Task` is one render's full configuration: where its result goes (a path under the sweep's
folder), the scene (a built-in name or a scene file, the resolution, `-D` parameters) and the
`RenderConfig` fields. Its *digest* is a SHA-256 over the scene's content (every array and
value of the loaded scene, `scene_digest`), the normalized configuration (strategy and its
parameters, techniques, spp or time budget, seed, resolution, every other field) and the code
version (`io.code_version`). A result is its image, its sidecar (`<path>.json`: the render's
stats, `run` metadata and `task`: digest, configuration, the host and worker that ran it) and
its layers; all are written atomically (`render.output.write_render`). A task whose sidecar
already holds its digest is skipped, so a killed sweep resumes where it stopped; tasks with the
same digest in one run render once (a shared reference).

    with Sweep("results/mine", workers=2) as sweep:        # or cluster="tcp://host:8786"
        done = sweep.run([Task("veach/power.exr", "veach", {"strategy": "power", "spp": 16})])
    done["veach/power.exr"].stats["wall_seconds"]

`workers=1` (the default) renders in this process with no engine. `workers=N` starts a local
Dask cluster of N worker processes, each pinned to its share of the CPUs (`pin_threads`), plus
one unpinned worker that offers the `machine` resource; `cluster=ADDRESS` connects to a running
scheduler (docs/cluster.md: how to start one, its workers, and Slurm jobs). Render tasks take
one `slot` resource; `exclusive` tasks (equal-time renders, whose wall time is the result) take
`machine` instead, and `Sweep.run` starts them only once every other task of the call has
finished, so one runs per machine at a time and never beside another render. Failures are
reported per task (`TaskResult.error`) and the sweep goes on; `Sweep` writes every outcome to
`<out>/sweep.json` when it closes. The library imports nothing from Dask unless asked to.
"""

import argparse
import dataclasses
import hashlib
import json
import logging
import os
import socket
import sys
import traceback
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import io
from .checks import integer

SLOT, MACHINE = "slot", "machine"  # the engine resources a worker offers
PIN_VARIABLE = "JAXMIS_WORKER_CPUS"  # CPUs a worker pins itself to ("0,1" or "0-3")
# thread-pool sizes of the libraries below JAX, read when each library loads
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMBA_NUM_THREADS")


@dataclasses.dataclass(frozen=True)
class Task:
    """One render: `path` (relative to the sweep's folder; `.exr`, `.npy` or `.png`), `scene`
    (a built-in name or a `.xml`/`.pbrt` file), `config` (`RenderConfig` fields; the strategy
    as a name, `{"name": ..., option: value}` or a strategy object), `resolution` (width,
    height; None: the scene's), `scene_params` (a scene file's `$name` values) and `exclusive`
    (alone on its machine: equal-time renders)."""

    path: str
    scene: str
    config: dict
    resolution: tuple[int, int] | None = None
    scene_params: dict = dataclasses.field(default_factory=dict)
    exclusive: bool = False


@dataclasses.dataclass
class TaskResult:
    """What became of a task: `status` 'done', 'skipped' (its result existed) or 'failed'
    (`error`: the exception's type and message); `stats`: its sidecar; `host`, `worker`: where
    it ran."""

    task: Task
    digest: str
    status: str
    stats: dict | None = None
    error: str | None = None
    host: str | None = None
    worker: str | None = None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """A sweep script's `--workers N` and `--cluster ADDRESS` options (`Sweep`'s)."""
    parser.add_argument("--workers", type=integer(1), default=1,
                        help="local worker processes (1: render in this process, no engine)")
    parser.add_argument("--cluster", metavar="ADDRESS",
                        help="a running Dask scheduler, e.g. tcp://host:8786 (docs/cluster.md)")


# ----------------------------------------------------------------------------- digests


def _feed(digest, value) -> None:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        digest.update(type(value).__name__.encode())
        for f in dataclasses.fields(value):
            digest.update(f.name.encode())
            _feed(digest, getattr(value, f.name))
    elif isinstance(value, np.ndarray):
        digest.update(f"{value.dtype}{value.shape}".encode())
        digest.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, list | tuple):
        digest.update(f"[{len(value)}".encode())
        for item in value:
            _feed(digest, item)
    elif isinstance(value, dict):
        digest.update(f"{{{len(value)}".encode())
        for key in sorted(value, key=repr):
            _feed(digest, key)
            _feed(digest, value[key])
    elif value is None or isinstance(value, str | bytes | bool | int | float | np.generic):
        digest.update(repr(value).encode())
    else:
        raise TypeError(f"scene_digest: cannot digest a {type(value).__name__}")


def scene_digest(scene) -> str:
    """SHA-256 of a loaded scene's content: every field, array bytes included (meshes and
    included files are in the arrays), except where each part was defined (`source`)."""
    digest = hashlib.sha256()
    _feed(digest, _without_sources(scene))
    return digest.hexdigest()


def _without_sources(value):
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _without_sources(getattr(value, f.name))
                for f in dataclasses.fields(value) if f.name != "source"}
    if isinstance(value, list | tuple):
        return [_without_sources(v) for v in value]
    return value


def load_task_scene(task: Task):
    """The task's scene at its resolution, and the warnings its loading gave (as text)."""
    from .render.builtin import BUILTIN_SCENES, builtin_scene
    from .render.command import load_any_scene

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if task.scene in BUILTIN_SCENES and task.resolution is not None:
            width, height = task.resolution
            scene = builtin_scene(task.scene, width=width, height=height)
        else:
            scene = load_any_scene(task.scene, task.scene_params or None)
            if task.resolution is not None:
                width, height = task.resolution
                scene = dataclasses.replace(scene, sensor=dataclasses.replace(
                    scene.sensor, width=width, height=height))
    return scene, [str(w.message) for w in caught]


def render_config(task: Task):
    """The task's `RenderConfig` (every field checked)."""
    from .estimators import Strategy, make_strategy
    from .render.render import RenderConfig

    config = dict(task.config)
    strategy = config.get("strategy", "power")
    if isinstance(strategy, dict):
        options = dict(strategy)
        strategy = make_strategy(options.pop("name"), **options)
    elif not isinstance(strategy, str | Strategy):
        raise ValueError(f"{task.path}: strategy: expected a name, a {{'name': ...}} dict or "
                         f"a strategy, got {strategy!r}")
    return RenderConfig(**(config | {"strategy": strategy}))


def normalized_config(config) -> dict:
    """A `RenderConfig` as JSON values, the strategy as its name and parameters."""
    fields = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    strategy = config.strategy
    fields["strategy"] = {"name": strategy.name, **dataclasses.asdict(strategy)}
    return json.loads(io.json_text(fields))


def x64_enabled() -> bool:
    """Whether this process computes in float64 (`jax_enable_x64`): tasks run so too."""
    jax = sys.modules.get("jax")
    return bool(jax is not None and jax.config.jax_enable_x64)


def task_digest(task: Task, scene_sha: str, x64: bool) -> str:
    """The digest keying the task's result (scene content, configuration, precision, code
    version)."""
    code = io.code_version()
    key = {"scene": scene_sha, "config": normalized_config(render_config(task)), "x64": x64,
           "output": Path(task.path).suffix.lower(),
           "code": {k: code.get(k) for k in ("version", "git_commit", "git_dirty")}}
    return hashlib.sha256(io.json_text(key).encode()).hexdigest()


def existing_result(out: Path, task: Task, digest: str) -> dict | None:
    """The sidecar of the task's result if it holds `digest` (and the image is there)."""
    image = out / task.path
    sidecar = image.with_name(image.name + ".json")
    try:
        stats = json.loads(sidecar.read_text())
    except (OSError, ValueError):
        return None
    if stats.get("task", {}).get("digest") != digest or not image.exists():
        return None
    return stats


# ------------------------------------------------------------------------------ workers


def cpu_shares(workers: int, cpus: Sequence[int] | None = None) -> list[list[int]]:
    """The CPUs of each of `workers` workers: equal contiguous shares of `cpus` (default the
    CPUs this process may run on), one CPU each (round robin) when there are more workers."""
    cpus = sorted(os.sched_getaffinity(0) if cpus is None else cpus)
    if workers >= len(cpus):
        return [[cpus[i % len(cpus)]] for i in range(workers)]
    return [cpus[i * len(cpus) // workers:(i + 1) * len(cpus) // workers]
            for i in range(workers)]


def worker_environment(cpus: Sequence[int]) -> dict[str, str]:
    """Environment variables that pin a worker process to `cpus` (`pin_threads` reads them)."""
    return {PIN_VARIABLE: ",".join(map(str, cpus)),
            **{name: str(len(cpus)) for name in THREAD_VARIABLES}}


def pin_threads() -> None:
    """Pin this process to the CPUs named by `JAXMIS_WORKER_CPUS` (if set), before JAX starts
    its CPU backend: XLA's thread pool, the renderer's CPU devices and Embree threads all size
    themselves from the CPUs a process may run on. Raises if JAX's backend already started."""
    text = os.environ.get(PIN_VARIABLE)
    if not text:
        return
    cpus = set()
    for part in text.split(","):
        low, _, high = part.partition("-")
        cpus.update(range(int(low), int(high or low) + 1))
    if os.sched_getaffinity(0) == cpus:
        return
    jax = sys.modules.get("jax")
    if jax is not None and jax._src.xla_bridge.backends_are_initialized():
        raise RuntimeError(f"{PIN_VARIABLE}: JAX's backend started before the worker pinned "
                           "its threads")
    os.sched_setaffinity(0, cpus)


def execute(task: Task, out: str, digest: str, x64: bool) -> dict:
    """Render `task` and write its result under `out` (in the process that calls it: this
    process, or a worker), in float64 where `x64`. Returns the sidecar's content."""
    pin_threads()
    import jax

    jax.config.update("jax_enable_x64", x64)
    from .render.output import write_render
    from .render.render import render

    scene, scene_warnings = load_task_scene(task)
    config = render_config(task)
    result = render(scene, config, progress=False)
    where = {"host": socket.gethostname(), "pid": os.getpid(), "worker": _worker_name(),
             "cpus": sorted(os.sched_getaffinity(0))}
    record = {"digest": digest, "path": task.path, "scene": task.scene,
              "scene_params": task.scene_params, "resolution": task.resolution,
              "exclusive": task.exclusive, "config": normalized_config(config), "x64": x64,
              "scene_warnings": scene_warnings, **where}
    meta = {"run": io.run_metadata(seed=config.seed, config=record["config"]), "task": record}
    write_render(result, Path(out) / task.path, meta)
    return {**result.stats, **meta}


def _worker_name() -> str | None:
    try:
        from distributed import get_worker
    except ImportError:
        return None
    try:
        return get_worker().address
    except ValueError:  # not in a worker
        return None


# -------------------------------------------------------------------------------- sweeps


class Sweep:
    """Runs tasks under `out`, in this process (`workers=1`, no `cluster`), on a local Dask
    cluster of `workers` pinned processes, or on the Dask scheduler at `cluster`. A context
    manager: closing it stops a local cluster and writes `<out>/sweep.json`."""

    def __init__(self, out, *, workers: int = 1, cluster: str | None = None,
                 progress: bool = True):
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
        self.out, self.workers, self.address = Path(out), workers, cluster
        self.progress = progress
        self.outcomes: dict[str, TaskResult] = {}
        self._client = self._cluster = None
        self._scene_digests: dict[tuple, str] = {}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def client(self):
        """The Dask client (None in-process); starts the local cluster on first use."""
        if self._client is None and (self.workers > 1 or self.address):
            from distributed import Client

            if self.address:
                self._client = Client(self.address)
            else:
                self._cluster = local_cluster(self.workers)
                self._client = Client(self._cluster)
        return self._client

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None
        if self.outcomes:
            io.write_json(self.out / "sweep.json", {
                "tasks": [_outcome_record(r) for r in self.outcomes.values()],
                "counts": _counts(self.outcomes.values()),
                "engine": {"workers": self.workers, "cluster": self.address}})

    def digest(self, task: Task) -> str:
        key = (task.scene, task.resolution, json.dumps(task.scene_params, sort_keys=True))
        if key not in self._scene_digests:
            self._scene_digests[key] = scene_digest(load_task_scene(task)[0])
        return task_digest(task, self._scene_digests[key], x64_enabled())

    def run(self, tasks: Iterable[Task]) -> dict[str, TaskResult]:
        """Run `tasks` (the non-exclusive ones first, then the exclusive ones); returns
        `{task.path: TaskResult}`. A task with a bad configuration fails alone."""
        tasks = list(tasks)
        results, pending = {}, []
        for task in tasks:
            try:
                digest = self.digest(task)
            except Exception as error:  # noqa: BLE001 - a bad task fails alone
                results[task.path] = TaskResult(task, "", "failed", error=_describe(error))
                continue
            stats = existing_result(self.out, task, digest)
            if stats is not None:
                where = stats.get("task", {})
                results[task.path] = TaskResult(task, digest, "skipped", stats,
                                                host=where.get("host"),
                                                worker=where.get("worker"))
            else:
                pending.append((task, digest))
        bar = _Progress(len(tasks), self.progress, results.values())
        for exclusive in (False, True):
            phase = [(t, d) for t, d in pending if t.exclusive == exclusive]
            if phase:
                run = self._run_remote if self.client is not None else self._run_here
                results.update(run(phase, exclusive, bar))
        bar.close()
        for result in results.values():
            if result.status == "failed":
                print(f"sweep: {result.task.path}: failed: {result.error}", file=sys.stderr)
        self.outcomes.update(results)
        return {task.path: results[task.path] for task in tasks}

    def _run_here(self, phase, exclusive, bar) -> dict[str, TaskResult]:
        done, first = {}, {}
        for task, digest in phase:
            bar.started()
            if digest in first:  # the same configuration: render once, copy the result
                result = _copy_result(self.out, first[digest], task, digest)
            else:
                try:
                    stats = execute(task, str(self.out), digest, x64_enabled())
                    result = TaskResult(task, digest, "done", stats, host=stats["task"]["host"])
                    first[digest] = result
                except Exception as error:  # noqa: BLE001 - reported per task, sweep goes on
                    result = TaskResult(task, digest, "failed", error=_describe(error))
            done[task.path] = result
            bar.finished(result)
        return done

    def _run_remote(self, phase, exclusive, bar) -> dict[str, TaskResult]:
        from distributed import as_completed

        resource = MACHINE if exclusive else SLOT
        self._check_resource(resource)
        futures, first, copies = {}, {}, []
        for task, digest in phase:
            if digest in first:
                copies.append((task, digest))
                continue
            future = self.client.submit(execute, task, str(self.out), digest, x64_enabled(),
                                        pure=False,
                                        resources={resource: 1},
                                        key=f"render-{digest[:20]}-{len(futures)}")
            futures[future] = (task, digest)
            first[digest] = future
        done, by_digest = {}, {}
        bar.started(min(len(futures), self._slots(resource)))
        for future in as_completed(futures):
            task, digest = futures[future]
            try:
                stats = future.result()
                result = TaskResult(task, digest, "done", stats, host=stats["task"]["host"],
                                    worker=stats["task"]["worker"])
            except Exception as error:  # noqa: BLE001 - reported per task, sweep goes on
                result = TaskResult(task, digest, "failed", error=_describe(error))
            done[task.path] = by_digest[digest] = result
            bar.finished(result, running=max(0, min(len(futures) - len(done),
                                                    self._slots(resource))))
        for task, digest in copies:
            result = _copy_result(self.out, by_digest[digest], task, digest)
            done[task.path] = result
            bar.finished(result)
        return done

    def _slots(self, resource: str) -> int:
        workers = self.client.scheduler_info(n_workers=-1)["workers"].values()
        return int(sum(w.get("resources", {}).get(resource, 0) for w in workers))

    def _check_resource(self, resource: str) -> None:
        if self._slots(resource) < 1:
            what = ("equal-time (exclusive) tasks need one worker per machine started with "
                    f"`--resources {MACHINE}=1`" if resource == MACHINE else
                    f"render tasks need workers started with `--resources {SLOT}=1`")
            raise RuntimeError(f"sweep: no worker of {self.address or 'the local cluster'} "
                               f"offers the '{resource}' resource: {what} (docs/cluster.md)")


def local_cluster(workers: int):
    """A Dask cluster on this machine: `workers` processes with one `slot` each, pinned to
    equal shares of the CPUs, and one unpinned process with the `machine` resource (for
    exclusive tasks; it idles while the others render)."""
    from distributed import Nanny, Scheduler, SpecCluster

    def spec(resources, env):
        return {"cls": Nanny, "options": {"nthreads": 1, "resources": resources, "env": env,
                                          "silence_logs": logging.ERROR}}

    specs = {f"slot-{i}": spec({SLOT: 1}, worker_environment(cpus))
             for i, cpus in enumerate(cpu_shares(workers))}
    specs["machine"] = spec({MACHINE: 1}, {})
    return SpecCluster(workers=specs, silence_logs=logging.ERROR, scheduler={
        "cls": Scheduler, "options": {"dashboard": False, "dashboard_address": None}})


def _copy_result(out: Path, source: TaskResult, task: Task, digest: str) -> TaskResult:
    """A task whose configuration equals an earlier one's in the same run: its files copied."""
    if source.status != "done":
        return TaskResult(task, digest, "failed", error=f"as {source.task.path}: "
                          f"{source.error}")
    src, dst = out / source.task.path, out / task.path
    suffixes = [""] + [s for s in (".json", ".layers.npz")
                       if src.with_name(src.name + s).exists()]
    stats = dict(source.stats) | {"task": dict(source.stats["task"]) | {"path": task.path}}
    with io.atomic_paths(*(dst.with_name(dst.name + s) for s in suffixes)) as tmps:
        for suffix, tmp in zip(suffixes, tmps):
            if suffix == ".json":
                Path(tmp).write_text(io.json_text(stats))
            else:
                Path(tmp).write_bytes(src.with_name(src.name + suffix).read_bytes())
    return TaskResult(task, digest, "done", stats, host=source.host, worker=source.worker)


def _describe(error: BaseException) -> str:
    text = f"{type(error).__name__}: {error}"
    if isinstance(error, (ValueError, OSError)):
        return text
    frames = traceback.extract_tb(error.__traceback__)
    return f"{text} (at {frames[-1].filename}:{frames[-1].lineno})" if frames else text


def _outcome_record(result: TaskResult) -> dict[str, Any]:
    stats = result.stats or {}
    return {"path": result.task.path, "digest": result.digest, "status": result.status,
            "error": result.error, "host": result.host, "worker": result.worker,
            "exclusive": result.task.exclusive, "wall_seconds": stats.get("wall_seconds"),
            "spp": stats.get("spp")}


def _counts(results) -> dict[str, int]:
    counts = {"done": 0, "skipped": 0, "failed": 0}
    for result in results:
        counts[result.status] += 1
    return counts


class _Progress:
    """One bar over a run's tasks: done (skipped included) / running / failed."""

    def __init__(self, total: int, enabled: bool, already: Iterable[TaskResult]):
        from tqdm import tqdm

        self.counts = _counts(already)
        self.running = 0
        self.bar = tqdm(total=total, unit="task", desc="sweep", disable=not enabled,
                        initial=sum(self.counts.values()))
        self.started(0)

    def started(self, running: int = 1) -> None:
        self.running = running
        self._show()

    def finished(self, result: TaskResult, running: int = 0) -> None:
        self.counts[result.status] += 1
        self.running = running
        self.bar.update(1)
        self._show()

    def _show(self) -> None:
        self.bar.set_postfix(done=self.counts["done"], skipped=self.counts["skipped"],
                             running=self.running, failed=self.counts["failed"], refresh=True)

    def close(self) -> None:
        self.bar.close()
