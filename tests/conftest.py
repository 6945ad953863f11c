import os

import jax
import pytest
from hypothesis import settings

# No persistent compilation cache in the tests' own processes: jaxlib 0.10.2 now and then
# segfaults deserializing a cached CPU kernel (three test workers crashed so, in
# `get_executable_and_time`, on this machine). Tests of subprocesses pass their own caches.
os.environ.setdefault("JAXMIS_COMPILATION_CACHE", "off")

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
