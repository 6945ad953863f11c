import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxmis import solve
from jaxmis.estimators import technique_index
from jaxmis.solve import SolveStatus


def _psd(rng, batch, n, rank=None):
    x = rng.normal(size=(batch, rank or n + 2, n)) * rng.uniform(0.01, 100, size=(batch, 1, n))
    return np.einsum("bsi,bsk->bik", x, x)


@pytest.mark.parametrize("n", [2, 3, 5, 8])
def test_solve_matches_numpy_on_full_rank_systems(n):
    rng = np.random.default_rng(n)
    A = _psd(rng, 300, n)
    b = rng.normal(size=(300, n))
    sol = solve.solve_alpha(A, b)
    expected = np.linalg.solve(A, b[..., None])[..., 0]
    np.testing.assert_allclose(sol.alpha, expected, rtol=1e-6, atol=1e-9)
    assert np.all(sol.status == SolveStatus.OK) and np.all(sol.rank == n)


def test_solve_channels_share_the_matrix():
    rng = np.random.default_rng(1)
    A = _psd(rng, 50, 3)
    b = rng.normal(size=(50, 3, 4))
    sol = solve.solve_alpha(A, b)
    np.testing.assert_allclose(sol.alpha, np.linalg.solve(A, b), rtol=1e-8, atol=1e-10)
    assert sol.alpha.shape == (50, 3, 4) and sol.status.shape == (50,)


def test_singular_systems_give_a_least_squares_solution_with_status():
    rng = np.random.default_rng(2)
    # two identical techniques: rows/columns 1 and 2 equal, b consistent
    A = _psd(rng, 100, 3)
    A[:, 2, :] = A[:, 1, :]
    A[:, :, 2] = A[:, :, 1]
    b = np.einsum("bik,bk->bi", A, rng.normal(size=(100, 3)))
    sol = solve.solve_alpha(A, b)
    assert np.all(sol.status == SolveStatus.RANK_DEFICIENT) and np.all(sol.rank == 2)
    np.testing.assert_allclose(np.einsum("bik,bk->bi", A, sol.alpha), b, rtol=1e-8, atol=1e-8)
    reference = solve.solve_alpha_lstsq(A, b)
    np.testing.assert_allclose(sol.alpha.sum(-1), reference.sum(-1), rtol=1e-8)


def test_zero_and_nonfinite_systems_fail_explicitly():
    A = np.stack([np.zeros((3, 3)), np.eye(3), np.eye(3)])
    A[1, 0, 1] = np.nan
    b = np.ones((3, 3))
    b[2, 2] = np.inf
    sol = solve.solve_alpha(A, b)
    np.testing.assert_array_equal(sol.status, [SolveStatus.FAILED] * 3)
    np.testing.assert_array_equal(sol.alpha[0], 0.0)
    assert np.all(np.isnan(sol.alpha[1:]))


def test_a_technique_that_never_has_density_is_dropped():
    A = np.diag([2.0, 0.0, 4.0])
    sol = solve.solve_alpha(A, np.array([1.0, 0.0, 2.0]))
    np.testing.assert_allclose(sol.alpha, [0.5, 0.0, 0.5])
    assert sol.status == SolveStatus.RANK_DEFICIENT


def test_solve_is_differentiable():
    rng = np.random.default_rng(3)
    A = jnp.asarray(_psd(rng, 1, 3)[0])
    b = jnp.asarray(rng.normal(size=3))
    check_grads(lambda A, b: solve.solve_alpha(A, b).alpha, (A, b), order=1)


def _samples(rng, counts, iterations=50):
    """Samples of a 3-technique problem on [0, 1] with analytic densities."""
    technique = technique_index(counts)
    x = rng.uniform(size=(iterations, len(technique)))
    pdfs = np.stack([np.ones_like(x), 2 * x, 3 * x**2], axis=-1)
    f = np.exp(x)
    return pdfs, f, technique


def test_accumulate_system_against_explicit_sums():
    rng = np.random.default_rng(4)
    counts = np.array([1, 2, 1])
    pdfs, f, technique = _samples(rng, counts, iterations=1)
    A, b = solve.accumulate_system(pdfs, f, technique, counts)
    d = pdfs @ counts
    np.testing.assert_allclose(A, np.einsum("tsi,tsk->tik", pdfs / d[..., None] ** 2, pdfs))
    np.testing.assert_allclose(b, np.einsum("tsi,ts->ti", pdfs / d[..., None] ** 2, f))
    # channels
    _, bc = solve.accumulate_system(pdfs, np.stack([f, 2 * f], -1), technique, counts)
    np.testing.assert_allclose(bc[..., 1], 2 * b)
    # power weights with beta -> 1 tend to the balance system
    Ap, _ = solve.accumulate_system(pdfs, f, technique, counts, heuristic="power", beta=1.0)
    np.testing.assert_allclose(Ap, A, rtol=1e-10)
    with pytest.raises(ValueError, match="heuristic"):
        solve.accumulate_system(pdfs, f, technique, counts, heuristic="nope")


def test_owen_zhou_equals_the_balance_direct_estimate():
    """Supplement Sec. 3: sum(h) of the regression equals sum(alpha) of the balance system."""
    rng = np.random.default_rng(5)
    counts = np.array([2, 3, 2])
    pdfs, f, technique = _samples(rng, counts, iterations=8)
    A, b = solve.accumulate_system(pdfs, f, technique, counts)
    direct = solve.solve_alpha(A.sum(0), b.sum(0)).alpha.sum()
    oz = solve.owen_zhou(pdfs.reshape(-1, 3), f.reshape(-1), counts)
    np.testing.assert_allclose(oz, direct, rtol=1e-9)


def test_fan_ridge_tends_to_owen_zhou_as_ridge_vanishes():
    rng = np.random.default_rng(6)
    counts = np.array([4, 4])
    x = rng.uniform(size=(1, 8))
    pdfs = np.stack([np.ones_like(x), 2 * x], axis=-1)
    f = np.exp(x) + x**3
    oz = solve.owen_zhou(pdfs[0], f[0], counts)
    errors = [abs(float(solve.fan_ridge(pdfs, f, counts, ridge=lam)) - float(oz))
              for lam in (1.0, 1e-2, 1e-4, 1e-6)]
    assert errors[-1] < 1e-5 * abs(float(oz)), errors
    assert all(e1 > e2 for e1, e2 in zip(errors, errors[1:])), errors
