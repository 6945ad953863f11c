import jax
import pytest

# Tests run in float64 (the renderer casts to float32 where Embree needs it).
jax.config.update("jax_enable_x64", True)


@pytest.fixture
def key():
    return jax.random.key(20190728)
