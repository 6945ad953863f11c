import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxmis import weights

COUNTS = jnp.array([1.0, 2.0, 1.0])
HEURISTICS = {
    "balance": weights.balance,
    "power": weights.power,
    "power3": functools.partial(weights.power, beta=3.0),
    "cutoff": weights.cutoff,
    "maximum": weights.maximum,
}


def _pdfs(key, shape=(500, 3)):
    p = jax.random.exponential(key, shape)
    return p.at[::7, 1].set(0.0).at[::11, :].set(0.0)  # zero densities, and all-zero rows


@pytest.mark.parametrize("name", HEURISTICS)
def test_heuristics_sum_to_one_where_any_density_is_positive(name, key):
    p = _pdfs(key)
    w = HEURISTICS[name](p, COUNTS)
    total = jnp.sum(w, axis=-1)
    covered = jnp.any(p > 0, axis=-1)
    assert jnp.all(jnp.isfinite(w))
    np.testing.assert_allclose(total[covered], 1.0, atol=1e-12)
    np.testing.assert_array_equal(total[~covered], 0.0)
    assert jnp.all(jnp.where(p == 0, w, 0.0) == 0), "zero density must get zero weight"
    assert jnp.all(w >= 0)


def test_heuristic_values_against_definitions():
    p = jnp.array([[1.0, 0.5, 0.2]])
    q = COUNTS * p
    np.testing.assert_allclose(weights.balance(p, COUNTS), q / q.sum())
    np.testing.assert_allclose(weights.power(p, COUNTS, 2.0), q**2 / (q**2).sum())
    # q = [1, 1, 0.2]: the maximum is tied; cutoff 0.5 drops the third technique
    np.testing.assert_allclose(weights.maximum(p, COUNTS), [[0.5, 0.5, 0.0]])
    np.testing.assert_allclose(weights.cutoff(p, COUNTS, 0.5), [[0.5, 0.5, 0.0]])
    np.testing.assert_allclose(weights.cutoff(p, COUNTS, 0.1), q / q.sum())
    np.testing.assert_allclose(weights.best_technique(p, 2), [[0.0, 0.0, 1.0]])


def test_power_heuristic_does_not_overflow():
    p = jnp.array([[1e200, 3e199, 0.0]])
    w = weights.power(p, jnp.ones(3), 4.0)
    np.testing.assert_allclose(w, [[1 / (1 + 0.3**4), 0.3**4 / (1 + 0.3**4), 0.0]])


@pytest.mark.parametrize("beta", [1e300, 1e-300])
def test_power_heuristic_extreme_beta(beta, key):
    """β = 1e300 (the maximum heuristic in the limit) and 1e-300 (equal weights among the
    positive densities): weights sum to one where any density is positive (a computed
    q_max / q_max below 1 used to underflow to 0 for β = 1e300), finite gradients."""
    p = jnp.concatenate([_pdfs(key, (20_000, 3)), jnp.array([[1e-300, 2e-300, 0.0],
                                                              [2e300, 1e300, 1.0]])])
    covered = jnp.any(p > 0, axis=-1)
    for fn in (weights.power, jax.jit(weights.power, static_argnums=2)):
        w = fn(p, COUNTS, beta)
        total = jnp.sum(w, axis=-1)
        assert jnp.all(jnp.isfinite(w)) and jnp.all(w >= 0)
        np.testing.assert_allclose(total[covered], 1.0, atol=1e-12)
        np.testing.assert_array_equal(total[~covered], 0.0)
        assert jnp.all(jnp.where(p == 0, w, 0.0) == 0)
    if beta > 1:  # all the weight on the largest q = n p (ties split; COUNTS = 1, 2, 1)
        np.testing.assert_allclose(w[-2:], [[0.0, 1.0, 0.0], [0.5, 0.5, 0.0]])
    else:  # equal weights among the positive densities
        np.testing.assert_allclose(w[-2:], [[0.5, 0.5, 0.0], [1 / 3, 1 / 3, 1 / 3]])
    g = jax.jacobian(lambda p: weights.power(p, COUNTS, beta))(p[-64:])
    assert jnp.all(jnp.isfinite(g))


def test_power_heuristic_gradients_scale_invariant():
    """w(s q) = w(q), so ∂w/∂p at s p is (∂w/∂p at p) / s, also for s = 1e-300, where
    q / q_max² would overflow; second-order gradients match finite differences (β = 2)."""
    p = jnp.array([[0.3, 0.7, 0.1], [1.0, 0.5, 0.2]])
    check_grads(lambda p: weights.power(p, COUNTS, 2.0), (p,), order=2, modes=["rev"])
    for beta in (0.5, 2.0, 3.0):
        fn = jax.jit(functools.partial(weights.power, counts=COUNTS, beta=beta))
        jac = jax.jacobian(fn)(p)
        np.testing.assert_allclose(jax.jacobian(fn)(p * 1e-300) * 1e-300, jac, atol=1e-14)


def test_optimal_weights_sum_to_one_and_may_be_negative(key):
    k1, k2, k3 = jax.random.split(key, 3)
    p = _pdfs(k1)
    f = jax.random.normal(k2, p.shape[:-1]).at[::5].set(0.0)
    alpha = 3.0 * jax.random.normal(k3, (3,))
    w = weights.optimal(p, f, alpha, COUNTS)
    assert jnp.all(jnp.isfinite(w))
    mask = (f != 0) & jnp.any(p > 0, axis=-1)
    np.testing.assert_allclose(jnp.sum(w, -1)[mask], 1.0, atol=1e-9)
    assert jnp.any(w < 0), "random alpha should produce negative weights somewhere"
    # where f == 0 the balance weights are reported
    np.testing.assert_allclose(w[f == 0], weights.balance(p, COUNTS)[f == 0])


def test_optimal_contribution_equals_weight_times_f_over_np(key):
    k1, k2, k3 = jax.random.split(key, 3)
    p = jax.random.exponential(k1, (200, 3)) + 0.1
    f = jax.random.normal(k2, (200,)) + 2.0
    alpha = jax.random.normal(k3, (3,))
    w = weights.optimal(p, f, alpha, COUNTS)
    np.testing.assert_allclose(
        weights.optimal_contribution(p, f, alpha, COUNTS), w * f[:, None] / (COUNTS * p),
        rtol=1e-9,
    )
    # alpha = 0 is the balance heuristic
    np.testing.assert_allclose(weights.optimal(p, f, jnp.zeros(3), COUNTS), weights.balance(p, COUNTS))


@pytest.mark.parametrize("name", ["balance", "power", "power3"])
def test_gradients_are_finite_at_zero_densities(name):
    fn = HEURISTICS[name]
    p = jnp.array([[0.0, 1.0, 2.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    g = jax.jacobian(lambda p: fn(p, COUNTS))(p)
    assert jnp.all(jnp.isfinite(g))


def test_heuristic_gradients_match_finite_differences(key):
    p = jax.random.exponential(key, (4, 3)) + 0.2
    for name in ("balance", "power3"):
        check_grads(lambda p: HEURISTICS[name](p, COUNTS)[:, 0], (p,), order=1, modes=["rev"])
    f = jnp.array([1.0, 2.0, -0.5, 3.0])
    check_grads(lambda a: weights.optimal(p, f, a, COUNTS), (jnp.array([0.3, -0.2, 0.5]),), order=1)


@pytest.mark.parametrize("n", [1, 2, 3, weights.UNROLL_MAX + 1])
def test_written_out_reductions_match_numpy(n, key):
    """`reduce_last` (written out up to UNROLL_MAX, jnp beyond) and the static-slice
    `own_technique` give numpy's sum, max, all and fancy-index results."""
    x = np.asarray(jax.random.normal(key, (5, 4, n)))
    np.testing.assert_allclose(weights.reduce_last(jnp.add, x), x.sum(-1, keepdims=True),
                               rtol=1e-6)
    np.testing.assert_array_equal(weights.reduce_last(jnp.maximum, x, keepdims=False),
                                  x.max(-1))
    np.testing.assert_array_equal(weights.reduce_last(jnp.logical_and, x > -1, keepdims=False),
                                  np.all(x > -1, -1))
    technique = np.arange(4) % n
    expected = x[:, np.arange(4), technique]
    np.testing.assert_array_equal(weights.own_technique(x, technique), expected)
    np.testing.assert_array_equal(weights.own_technique(x, jnp.asarray(technique)), expected)


def test_power_integer_exponent_matches_general_power(key):
    """beta = 2 (multiplied out) against beta = 2 + 1e-9 (XLA's pow) and the definition."""
    p = jax.random.uniform(key, (64, 3)) * jnp.array([1.0, 1e-3, 10.0])
    counts = jnp.array([1.0, 2.0, 1.0])
    q = np.asarray(counts * p, np.float64)
    definition = q**2 / np.sum(q**2, -1, keepdims=True)
    np.testing.assert_allclose(weights.power(p, counts, 2.0), definition, rtol=1e-5)
    np.testing.assert_allclose(weights.power(p, counts, 2.0), weights.power(p, counts, 2.0 + 1e-9),
                               rtol=1e-5)
