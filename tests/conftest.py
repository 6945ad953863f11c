import gc
import os

import jax
import pytest
from hypothesis import settings

# Tests run in float64 (the renderer casts to float32 where Embree needs it).
jax.config.update("jax_enable_x64", True)
# Every kernel a test compiles goes to the persistent compile cache (the library's directory,
# as jaxmis.render.passes sets it), not only those that took over a second (JAX's default
# threshold, which skips nearly all of the suite's small kernels): a second run reads them
# back instead of compiling them (tests/test_weights.py: 38 -> 12 s of CPU).
jax.config.update("jax_compilation_cache_dir", os.environ.get(
    "JAXMIS_COMPILATION_CACHE", os.path.expanduser("~/.cache/jaxmis/xla")))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)

# Property-based tests draw the same examples on every run and machine: derandomized, no
# example database; hypothesis is pinned in pyproject.toml, since its example generation
# changes between versions. Tests set their own example counts.
settings.register_profile("jaxmis", derandomize=True, database=None, deadline=None,
                          print_blob=True)
settings.load_profile("jaxmis")


def pytest_configure(config):
    if os.environ.get("JAXMIS_TEST_PROFILE"):  # per-test CPU and compile time (suite_profile)
        from suite_profile import SuiteProfile
        config.pluginmanager.register(SuiteProfile(
            os.environ["JAXMIS_TEST_PROFILE"], hasattr(config, "workerinput")), "suite-profile")


@pytest.fixture
def key():
    return jax.random.key(20190728)


@pytest.fixture
def no_work(monkeypatch):
    """Fail if a render pass or a selection training starts: errors must come before any
    work."""
    from jaxmis.render import render as R

    def trap(*a, **k):
        raise AssertionError("work started before the input was rejected")
    monkeypatch.setattr(R, "Pipeline", trap)
    monkeypatch.setattr(R, "train_selection", trap)


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_kernels():
    """Drop every compiled kernel after each test module. Each XLA:CPU executable keeps about
    3 memory maps (measured: 300 small kernels, 423 -> 1391 maps; 497 after
    `jax.clear_caches()`), and a worker of the whole suite passed Linux's 65,530 maps per
    process (`vm.max_map_count`), after which XLA aborted or segfaulted inside a compile."""
    yield
    jax.clear_caches()
    gc.collect()
