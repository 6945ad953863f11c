"""Per-test CPU and XLA compile time (`JAXMIS_TEST_PROFILE=FILE.json python -m pytest ...`).

Each test's record covers its setup, call and teardown (a module fixture's work lands on the
test that first needs it): the process's CPU time (all threads) plus that of the subprocesses
it waited for, the wall time, and JAX's compile events (`jax.monitoring`): the seconds and
count of backend compiles (XLA; a read from the persistent cache counts as one, with its
seconds), the cache hits, and the seconds of tracing and lowering (JSON only: these are wall
times, and the Embree path's worker threads trace at once, so they overlap). With xdist the
workers send their records with the test reports; the run writes them all to FILE.json and
prints the heaviest tests and files.
"""
import collections
import json
import resource
import time

import jax
import pytest

_EVENTS = {
    "/jax/core/compile/backend_compile_duration": "compile_s",
    "/jax/compilation_cache/cache_retrieval_time_sec": "cache_read_s",
    "/jax/core/compile/jaxpr_trace_duration": "trace_s",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
}
_COUNTS = {
    "/jax/core/compile/backend_compile_duration": "compiles",
    "/jax/compilation_cache/cache_retrieval_time_sec": "cache_hits",
}
_SHOWN = 15


def _cpu_s():
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


class SuiteProfile:
    def __init__(self, path, is_worker):
        self.path = path
        self.is_worker = is_worker
        # this process's running sums of the events
        self.totals = collections.Counter(
            dict.fromkeys([*_EVENTS.values(), *_COUNTS.values()], 0))
        self.records = []  # the controller's (or a run without xdist's) collected records
        jax.monitoring.register_event_duration_secs_listener(self._on_duration)

    def _on_duration(self, event, duration, **_):
        if event in _EVENTS:
            self.totals[_EVENTS[event]] += duration
        if event in _COUNTS:
            self.totals[_COUNTS[event]] += 1

    def _snapshot(self):
        return dict(self.totals, cpu_s=_cpu_s(), wall_s=time.perf_counter())

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item):
        item.stash[_START] = self._snapshot()
        yield

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_makereport(self, item, call):
        outcome = yield
        if call.when != "teardown" or _START not in item.stash:
            return
        start, end = item.stash[_START], self._snapshot()
        record = {k: round(end[k] - start.get(k, 0), 4) for k in end}
        outcome.get_result().user_properties.append(("suite_profile", record))

    def pytest_runtest_logreport(self, report):
        if self.is_worker:
            return
        for name, record in report.user_properties:
            if name == "suite_profile" and report.when == "teardown":
                self.records.append(dict(record, test=report.nodeid))

    def pytest_terminal_summary(self, terminalreporter):
        if not self.records:
            return
        with open(self.path, "w") as out:
            json.dump(self.records, out, indent=0)
        write = terminalreporter.write_line
        per_file = collections.defaultdict(collections.Counter)
        for record in self.records:
            per_file[record["test"].split("::")[0]].update(
                {k: v for k, v in record.items() if k != "test"})
        total = sum((collections.Counter({k: v for k, v in r.items() if k != "test"})
                     for r in self.records), collections.Counter())
        write(f"suite profile ({len(self.records)} tests, {self.path}): CPU {total['cpu_s']:.0f}"
              f" s, backend compile {total['compile_s']:.0f} s ({total['compiles']:.0f}"
              f" compiles, {total['cache_hits']:.0f} of them cache hits)")
        rows = {"tests": [(r["test"], r) for r in self.records], "files": per_file.items()}
        for key, label in (("cpu_s", "CPU"), ("compile_s", "backend compile")):
            for kind, subset in rows.items():
                write(f"-- {kind} by {label} s: CPU, compile (compiles/cache hits), wall")
                for name, r in sorted(subset, key=lambda nr: -nr[1].get(key, 0))[:_SHOWN]:
                    write(f"{r['cpu_s']:7.1f} {r.get('compile_s', 0):6.1f}"
                          f" ({r.get('compiles', 0):3.0f}/{r.get('cache_hits', 0):3.0f})"
                          f" {r['wall_s']:6.1f}  {name}")


_START = pytest.StashKey[dict]()
