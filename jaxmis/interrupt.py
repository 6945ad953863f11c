"""SIGINT and SIGTERM for the command line: recorded by the handler, acted on at safe points,
and, where the main thread is stuck in native code, by a watchdog.

A Python signal handler that raises can land anywhere, inside a JAX callback that swallows the
exception (`Exception ignored in: <function _xla_gc_callback>`, after which the run finished
and wrote its output) or between a writer's steps. So within `interruptible()`:

- the handler only records the first signal; `check()` raises `Interrupted` once one has
  arrived. The render loop calls it between kernel calls, the toy study between chunks, and
  `jaxmis.io.atomic_paths` before it renames a result into place, so that an interrupted run
  writes no result (checkpoints excepted);
- a watchdog thread learns of the signal through `signal.set_wakeup_fd` (written by the C-level
  handler even while the main thread is inside a compile, where no Python handler can run).
  If the run has not ended `GRACE_SECONDS` later, or at a second signal, it removes the
  temporary files of unfinished atomic writes, prints the run's one line and ends the process
  with `os._exit(128 + signum)`, never between the renames of one atomic write.
"""

import contextlib
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

GRACE_SECONDS = 2.0  # from a signal to the watchdog's exit, unless the run has ended
SIGNALS = (signal.SIGINT, signal.SIGTERM)

_signum: int | None = None  # the first signal received within `interruptible()`
_renaming = threading.Lock()  # held by `jaxmis.io` while it renames results into place
_temporaries: set[Path] = set()  # temporary files of unfinished atomic writes
_saving = 0  # checkpoint writes in progress: the watchdog lets them finish (first signal)


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; `signum` says which."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def message(command: str | None, signum: int) -> str:
    """The one line an interrupted command prints."""
    return f"jaxmis{f' {command}' if command else ''}: interrupted ({signal.Signals(signum).name})"


def received() -> int | None:
    """The signal received within `interruptible()`, if any."""
    return _signum


def check() -> None:
    """Raise `Interrupted` if SIGINT or SIGTERM has arrived (within `interruptible()`)."""
    if _signum is not None:
        raise Interrupted(_signum)


@contextlib.contextmanager
def temporary(path: Path) -> Iterator[None]:
    """Register `path` as a temporary file, which the watchdog removes before it exits."""
    _temporaries.add(path)
    try:
        yield
    finally:
        _temporaries.discard(path)


@contextlib.contextmanager
def renaming() -> Iterator[None]:
    """Hold off the watchdog's exit while results are renamed into place."""
    with _renaming:
        yield


@contextlib.contextmanager
def saving() -> Iterator[None]:
    """A checkpoint is being written: the watchdog waits for it past the grace period (a
    second signal does not)."""
    global _saving
    _saving += 1
    try:
        yield
    finally:
        _saving -= 1


def _record(signum: int) -> None:
    global _signum
    if _signum is None:
        _signum = signum


def _exit(command: str | None, signum: int) -> None:
    """Remove the temporaries and end the process (not between two renames)."""
    with _renaming:
        for path in list(_temporaries):
            with contextlib.suppress(OSError):
                path.unlink()
        os.write(2, f"\n{message(command, signum)}\n".encode())
        os._exit(128 + signum)


def _watch(command: str | None, wakeup: socket.socket) -> None:
    """The watchdog: a byte on `wakeup` is a signal number (0: the run has ended; other
    signals with Python handlers, as SIGALRM, are ignored)."""
    signum = None
    while signum not in (0, *SIGNALS):
        signum = wakeup.recv(1)[0]
    if not signum:
        return
    _record(signum)
    deadline = time.monotonic() + GRACE_SECONDS
    while True:
        wakeup.settimeout(max(deadline - time.monotonic(), 0.01) if not _saving else 0.1)
        try:
            byte = wakeup.recv(1)[0]
        except TimeoutError:
            byte = None
        if byte == 0:
            return
        if byte in SIGNALS or byte is None and time.monotonic() >= deadline and not _saving:
            _exit(command, _signum or signum)  # a second signal, or late


@contextlib.contextmanager
def interruptible(command: str | None) -> Iterator[None]:
    """Record SIGINT and SIGTERM (see the module's description) for the block, also in a
    process started with them ignored or blocked (as by some launchers and test runners). Main
    thread only; elsewhere a no-op. `command` names the run in the watchdog's line."""
    global _signum
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _signum = None
    reader, writer = socket.socketpair()
    writer.setblocking(False)
    previous = {s: signal.signal(s, lambda signum, frame: _record(signum)) for s in SIGNALS}
    previous_fd = signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    posix = hasattr(signal, "pthread_sigmask")
    mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS) if posix else None
    watchdog = threading.Thread(target=_watch, args=(command, reader), daemon=True,
                                name="jaxmis-interrupt-watchdog")
    watchdog.start()
    try:
        yield
    finally:
        if posix:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        signal.set_wakeup_fd(previous_fd)
        for s, h in previous.items():
            signal.signal(s, h)
        with contextlib.suppress(OSError):
            writer.send(b"\0")
        watchdog.join(1.0)
        reader.close()
        writer.close()
        _signum = None


def end_process(status: int) -> None:
    """Flush the standard streams and end the process with `status` at once, skipping the
    interpreter's teardown (where threads still compiling can hang it or crash it)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(status)
