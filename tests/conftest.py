import gc

import jax
import pytest
from hypothesis import settings

# Tests run in float64 (the renderer casts to float32 where Embree needs it).
jax.config.update("jax_enable_x64", True)

# Property-based tests draw the same examples on every run and machine: derandomized, no
# example database; hypothesis is pinned in pyproject.toml, since its example generation
# changes between versions. Tests set their own example counts.
settings.register_profile("jaxmis", derandomize=True, database=None, deadline=None,
                          print_blob=True)
settings.load_profile("jaxmis")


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
