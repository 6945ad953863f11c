"""Atomic result files and run metadata, shared by every command that writes results.

Every writer goes through a temporary file in the destination's folder that is renamed over the
destination once complete, so a reader never sees a half-written file, and an interrupted run
leaves the previous result in place.
"""

import contextlib
import datetime
import functools
import hashlib
import importlib.metadata
import io
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import interrupt

DEFAULT_PACKAGES = ("jaxmis", "jax", "jaxlib", "numpy", "scipy", "equinox")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path to write `path` through, for writers that want a file name
    (`matplotlib.pyplot.savefig`, `imageio.imwrite`, ...).

    The temporary file lies in the same folder (created if needed) and keeps the suffix, so
    format detection by extension still works. It replaces `path` when the block exits
    normally and is removed when the block raises.

    **Arguments:**
    - `path`: the destination.

    **Returns:** a context manager yielding the temporary `Path`.
    """
    with atomic_paths(path) as (tmp,):
        yield tmp


class WriteError(OSError):
    """A result could not be written (a full disk, a folder gone): `cannot write PATH:
    reason`."""

    def __str__(self):
        return self.strerror


@contextlib.contextmanager
def atomic_paths(*paths: str | os.PathLike, checkpoint: bool = False) -> Iterator[list[Path]]:
    """`atomic_path` for several files written together (an image and its sidecars): each
    is renamed into place only once the whole block has finished, so an error or an interrupt
    leaves none of them half-written.

    An `OSError` in the block (write to the temporaries through `Stream` where the writer
    takes a file object, so that numpy's and OpenEXR's errors carry their cause) becomes a
    `WriteError` naming the destination. Once SIGINT or SIGTERM has arrived
    (`jaxmis.interrupt`), nothing is renamed into place (`Interrupted` is raised), unless the
    files are a `checkpoint`, which an interrupted run writes on its way out.

    **Returns:** a context manager yielding the temporary `Path`s, in the order of `paths`.
    """
    paths = [Path(p) for p in paths]
    tmps = []
    with contextlib.ExitStack() as registered:
        if checkpoint:
            registered.enter_context(interrupt.saving())
        try:
            for path in paths:
                path.parent.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.",
                                           suffix=path.suffix)
                os.close(fd)
                tmps.append(Path(tmp))
                registered.enter_context(interrupt.temporary(tmps[-1]))
            yield tmps
            umask = os.umask(0)
            os.umask(umask)
            # an interrupt lands after all renames, or before any
            with interrupt.renaming(), signals_deferred():
                if not checkpoint:
                    interrupt.check()
                for tmp, path in zip(tmps, paths):
                    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; the usual permissions
                    os.replace(tmp, path)
        except WriteError:
            raise
        except OSError as error:
            # the file named, else the one being created, else the first (written together)
            named = [p for t, p in zip(tmps, paths) if str(t) == error.filename]
            failed = named[0] if named else paths[len(tmps) if len(tmps) < len(paths) else 0]
            raise WriteError(error.errno, f"cannot write {failed}: "
                             f"{error.strerror or error}") from None
        finally:
            for tmp in tmps:
                tmp.unlink(missing_ok=True)


class Stream(io.RawIOBase):
    """`file` (opened for binary writing) as a plain writable stream: numpy writes a real
    file with `tofile`, whose failures ("12288 requested and 992 written") lose their cause;
    through this it calls `write`, whose `OSError` keeps it (`No space left on device`) and
    gains the file's name."""

    def __init__(self, file):
        self.file = file

    def writable(self):
        return True

    def seekable(self):
        return True

    def write(self, data):
        try:
            return self.file.write(data)
        except OSError as error:
            raise OSError(error.errno, error.strerror, self.file.name) from None

    def tell(self):
        return self.file.tell()

    def seek(self, offset, whence=0):
        return self.file.seek(offset, whence)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM until the block ends (POSIX; elsewhere a no-op)."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically (temporary file, fsync, rename). Returns the path."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as file:
            file.write(data)
            file.flush()
            os.fsync(file.fileno())
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write `text` (UTF-8) to `path` atomically. Returns the path."""
    return write_bytes(path, text.encode("utf-8"))


def _to_builtin(value: Any) -> Any:
    """`json.dumps` hook: arrays become (nested) lists, array scalars Python numbers."""
    if hasattr(value, "__array__"):
        array = np.asarray(value)
        return array.item() if array.ndim == 0 else array.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def json_text(obj: Any, *, indent: int = 2) -> str:
    """`obj` as JSON text (with a final newline), as `write_json` writes it."""
    return json.dumps(obj, indent=indent, default=_to_builtin) + "\n"


def write_json(path: str | os.PathLike, obj: Any, *, indent: int = 2) -> Path:
    """Write `obj` as JSON to `path` atomically. Returns the path.

    NumPy/JAX arrays and scalars are converted to lists and numbers. Non-finite floats are
    written as `NaN`/`Infinity` (Python's `json` reads them back; strict parsers do not).
    """
    return write_text(path, json_text(obj, indent=indent))


def run_metadata(
    *,
    command: Sequence[str] | None = None,
    seed: int | None = None,
    config: dict | None = None,
    packages: Sequence[str] = DEFAULT_PACKAGES,
) -> dict:
    """What is needed to reproduce a result: command line, seed, configuration, versions,
    the code's version (`code_version`), time.

    **Arguments:**
    - `command`: the command line (default `sys.argv`).
    - `seed`: the random seed used.
    - `config`: every other setting that affects the result.
    - `packages`: distributions whose installed versions are recorded (missing ones as None).

    **Returns:** `{"command", "seed", "config", "versions", "code", "timestamp"}`,
    JSON-serializable; `versions` also holds `python` and `platform`, `timestamp` is UTC
    ISO 8601.
    """
    versions = {"python": platform.python_version(), "platform": platform.platform()}
    for name in packages:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "command": list(sys.argv if command is None else command),
        "seed": seed,
        "config": dict(config or {}),
        "versions": versions,
        "code": code_version(),
        "timestamp": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


@functools.cache
def code_version() -> dict:
    """The running jaxmis: `{"version", "git_commit", "git_dirty"}`, the package version and,
    when it runs from a git checkout, the commit and whether tracked files differ from it
    (None where git or the checkout is missing)."""
    try:
        version = importlib.metadata.version("jaxmis")
    except importlib.metadata.PackageNotFoundError:
        version = None
    root = Path(__file__).resolve().parent.parent

    def git(*args):
        try:
            done = subprocess.run(["git", "-C", str(root), *args], capture_output=True,
                                  text=True, timeout=10, check=True)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip()

    commit = git("rev-parse", "HEAD") if (root / ".git").exists() else None
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"version": version, "git_commit": commit,
            "git_dirty": None if status is None else bool(status)}


def file_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes (hex)."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
