r"""The optimal-MIS linear system $A\alpha = b$: estimation from samples, batched solves, and
the regression variants of Owen & Zhou (2000) and Fan et al. (2006).

Samples are passed flat: `pdfs[..., s, i]` is technique $i$'s density at sample $s$,
`f[..., s]` (or `f[..., s, c]` with a channel axis) the integrand there, and `technique[s]`
the index of the technique that drew sample $s$; `counts[i]` is $n_i$, the number of samples per
technique in one set (one iteration).
"""

import enum
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int

from . import weights as _weights


class SolveStatus(enum.IntEnum):
    """Outcome of `solve_alpha` for one system."""

    OK = 0  # full rank: the unique solution
    RANK_DEFICIENT = 1  # dependent techniques dropped: a least-squares (exact) solution
    FAILED = 2  # non-finite input or A == 0: alpha is NaN (non-finite) or 0 (A == 0)


class AlphaSolution(NamedTuple):
    alpha: Array  # [..., N] or [..., N, C]
    status: Array  # [...] int32, values of SolveStatus
    rank: Array  # [...] int32, number of techniques kept


def accumulate_system(
    pdfs: Float[ArrayLike, "... samples techniques"],
    f: Float[ArrayLike, "..."],
    technique: Int[ArrayLike, " samples"],
    counts: Float[ArrayLike, " techniques"],
    *,
    heuristic: str = "balance",
    beta: float = 2.0,
) -> tuple[Float[Array, "... techniques techniques"], Float[Array, "..."]]:
    r"""MIS estimates of $A_{ik} = \int p_i p_k / d$ and $b_i = \int f p_i / d$
    ($d = \sum_j n_j p_j$).

    Each sample adds $\frac{w_t}{n_t p_t}\,p_i p_k / d$ to $\hat A_{ik}$ and
    $\frac{w_t}{n_t p_t}\,f\,p_i / d$ to $\hat b_i$, with $w$ the `heuristic` weights ('balance':
    the paper's default, each term is then $p_i p_k / d^2$; or 'power' with exponent `beta`).
    Summing the results of several sample sets and dividing by their number gives the estimate
    over all of them (the scale cancels in $\alpha$).
    """
    pdfs = jnp.asarray(pdfs)
    f = jnp.asarray(f, dtype=pdfs.dtype)
    counts = jnp.asarray(counts, dtype=pdfs.dtype)
    if heuristic not in ("balance", "power"):
        raise ValueError(f"heuristic must be 'balance' or 'power', got {heuristic!r}")
    weight_fn = (_weights.balance if heuristic == "balance"
                 else functools.partial(_weights.power, beta=beta))
    mixture = _weights.reduce_last(jnp.add, counts * pdfs, keepdims=False)
    g = _weights.sample_factors(pdfs, technique, counts, weight_fn) * _weights._safe_divide(
        1.0, mixture)
    gp = g[..., None] * pdfs
    A = _sample_outer_sum(gp, pdfs)
    b = _sample_outer_sum(gp, f) if f.ndim == pdfs.ndim else _sample_outer_sum(
        gp, f[..., None])[..., 0]
    return A, b


def _sample_outer_sum(x, y):
    """`sum_s x[..., s, i] y[..., s, k]`, written out over a short sample axis (see
    `weights.UNROLL_MAX`: XLA's CPU contraction of short axes is several times slower)."""
    if x.shape[-2] > _weights.UNROLL_MAX:
        return jnp.einsum("...si,...sk->...ik", x, y)
    return functools.reduce(jnp.add, [x[..., s, :, None] * y[..., s, None, :]
                                      for s in range(x.shape[-2])])


def default_rtol(dtype) -> float:
    """Relative pivot below which a technique counts as linearly dependent on earlier ones."""
    return 1e-10 if jnp.finfo(dtype).bits == 64 else 1e-5


@functools.partial(jax.jit, static_argnames=("rtol",))
def solve_alpha(
    A: Float[ArrayLike, "... techniques techniques"],
    b: Float[ArrayLike, "..."],
    *,
    rtol: float | None = None,
    ridge: float | ArrayLike = 0.0,
) -> AlphaSolution:
    r"""Solve the symmetric positive semidefinite systems $A\alpha = b$, batched.

    A Jacobi-scaled Cholesky factorization, unrolled over the (small, static) technique axis
    so that every step is elementwise over the batch. A technique whose pivot falls below
    `rtol` (relative to its diagonal) is linearly dependent on the earlier ones: it is dropped
    ($\alpha_i = 0$) and the remaining system solved. Because $b$ lies in the range of $A$ for
    both exact and sample-estimated systems, this is an exact least-squares solution, and
    every least-squares solution has the same $\sum\alpha$ and the same variance.

    **Arguments:**
    - `A`: `[..., N, N]`, symmetric PSD.
    - `b`: `[..., N]` or `[..., N, C]` (channels share $A$).
    - `rtol`: pivot tolerance; `default_rtol(dtype)` if None.
    - `ridge`: Tikhonov weight relative to the diagonal, solving $(A + \lambda\,
      \mathrm{diag}(A))\alpha = b$ (scalar or per system): shrinks $\alpha$ along
      ill-determined directions of a sample-estimated $A$. 0: the exact solve.

    **Returns:** `AlphaSolution(alpha, status, rank)`; `status` per system (`SolveStatus`).
    """
    A = jnp.asarray(A)
    b = jnp.asarray(b, dtype=A.dtype)
    n = A.shape[-1]
    if A.shape[-2] != n or b.shape[A.ndim - 2] != n:
        raise ValueError(f"A must be [..., N, N] and b [..., N(, C)]; got {A.shape}, {b.shape}")
    vector = b.ndim == A.ndim - 1
    rhs = b[..., None] if vector else b
    tol = default_rtol(A.dtype) if rtol is None else rtol

    # Technique axes first, so that every entry is a contiguous batch array.
    A_t = jnp.moveaxis(A, (-2, -1), (0, 1))[..., None]  # [N, N, ..., 1]: against the channels
    rhs_t = jnp.moveaxis(rhs, -2, 0)

    def entry(i, k):
        return A_t[i, k]

    diag = [entry(i, i) for i in range(n)]
    finite = jnp.all(jnp.isfinite(A), axis=(-2, -1)) & jnp.all(
        jnp.isfinite(rhs), axis=(-2, -1)
    )
    pos = [d > 0 for d in diag]
    scale = [jnp.where(p, jax.lax.rsqrt(jnp.where(p, d, 1.0)), 0.0) for p, d in zip(pos, diag)]
    ridge = jnp.asarray(ridge, A.dtype)[..., None]  # against the channels
    m = [[entry(i, k) * scale[i] * scale[k] + (ridge * pos[i] if i == k else 0.0)
          for k in range(n)] for i in range(n)]

    lower = [[None] * n for _ in range(n)]
    keep = []
    for j in range(n):
        pivot = m[j][j] - sum((lower[j][k] ** 2 for k in range(j)), jnp.zeros_like(m[j][j]))
        ok = pos[j] & (pivot > tol)
        root = jnp.sqrt(jnp.where(ok, pivot, 1.0))
        keep.append(ok)
        lower[j][j] = root
        for i in range(j + 1, n):
            off = m[i][j] - sum((lower[i][k] * lower[j][k] for k in range(j)), 0.0)
            lower[i][j] = jnp.where(ok, off / root, 0.0)

    c = [rhs_t[i] * scale[i] for i in range(n)]
    y = [None] * n
    for j in range(n):
        acc = c[j] - sum((lower[j][k] * y[k] for k in range(j)), 0.0)
        y[j] = jnp.where(keep[j], acc / lower[j][j], 0.0)
    z = [None] * n
    for j in reversed(range(n)):
        acc = y[j] - sum((lower[k][j] * z[k] for k in range(j + 1, n)), 0.0)
        z[j] = jnp.where(keep[j], acc / lower[j][j], 0.0)
    alpha = jnp.stack([z[i] * scale[i] for i in range(n)], axis=-2)

    rank = sum(k[..., 0].astype(jnp.int32) for k in keep)
    status = jnp.where(rank == n, SolveStatus.OK, SolveStatus.RANK_DEFICIENT)
    status = jnp.where(finite & (rank > 0), status, SolveStatus.FAILED).astype(jnp.int32)
    alpha = jnp.where(finite[..., None, None], alpha, jnp.nan)
    return AlphaSolution(alpha[..., 0] if vector else alpha, status, rank)


def solve_alpha_lstsq(
    A: Float[ArrayLike, "... techniques techniques"],
    b: Float[ArrayLike, "..."],
) -> Float[Array, "..."]:
    """Minimum-norm least-squares solution by SVD (pseudo-inverse): slower, a reference."""
    A = jnp.asarray(A)
    b = jnp.asarray(b, dtype=A.dtype)
    pinv = jnp.linalg.pinv(A, hermitian=True)
    if b.ndim == A.ndim - 1:
        return jnp.einsum("...ik,...k->...i", pinv, b)
    return pinv @ b


def _regression_rows(pdfs, f, counts):
    r"""Owen & Zhou's regressors $p_k / p_c$ and observations $f / p_c$, $p_c = \sum n p / M$."""
    counts = jnp.asarray(counts, dtype=pdfs.dtype)
    p_c = jnp.sum(counts * pdfs, axis=-1) / jnp.sum(counts)
    inv = _weights._safe_divide(1.0, p_c)
    return pdfs * inv[..., None], f * (inv[..., None] if f.ndim == pdfs.ndim else inv)


def owen_zhou(
    pdfs: Float[ArrayLike, "... samples techniques"],
    f: Float[ArrayLike, "... samples"],
    counts: Float[ArrayLike, " techniques"],
) -> Float[Array, "..."]:
    r"""Owen & Zhou's regression estimate $\sum_k h_k$ of $F$ from one set of samples.

    Regresses $f/p_c$ on an intercept and the regressors $p_k/p_c$ (supplement Eq. S3) by SVD
    least squares. The normal equations are singular (the intercept is a combination of the
    regressors); every solution has the same $\sum h$, so the minimum-norm one is used.
    """
    pdfs = jnp.asarray(pdfs)
    d, y = _regression_rows(pdfs, jnp.asarray(f, dtype=pdfs.dtype), counts)
    design = jnp.concatenate([jnp.ones_like(d[..., :1]), d], axis=-1)
    h = jnp.einsum("...is,...s->...i", jnp.linalg.pinv(design), y)
    return jnp.sum(h, axis=-1)


def fan_system(
    pdfs: Float[ArrayLike, "... samples techniques"],
    f: Float[ArrayLike, "..."],
    counts: Float[ArrayLike, " techniques"],
) -> tuple[Float[Array, "... techniques techniques"], Float[Array, "..."]]:
    r"""Fan et al.'s normal equations $D^T D$, $D^T f$ of one batch of samples (`counts[i]`
    of technique $i$ in the batch): rows $(1, d_1, \dots, d_{N-1})$, the regressors
    $d_k = p_k / p_c$ with the last technique's column dropped, observations $f / p_c$.
    `f` is `[..., S]` or `[..., S, C]` (channels share $D$)."""
    pdfs = jnp.asarray(pdfs)
    d, y = _regression_rows(pdfs, jnp.asarray(f, dtype=pdfs.dtype), counts)
    rows = jnp.concatenate([jnp.ones_like(d[..., :1]), d[..., :-1]], axis=-1)
    gram = jnp.einsum("...si,...sk->...ik", rows, rows)
    if y.ndim == pdfs.ndim:
        return gram, jnp.einsum("...si,...sc->...ic", rows, y)
    return gram, jnp.einsum("...si,...s->...i", rows, y)


def fan_ridge(
    pdfs: Float[ArrayLike, "... batches samples techniques"],
    f: Float[ArrayLike, "... batches samples"],
    counts: Float[ArrayLike, " techniques"],
    *,
    ridge: float = 1.0,
) -> Float[Array, "..."]:
    r"""Fan et al.'s ridge-regularized regression, the supplement's Algorithm 3.

    Per batch of $M = \sum n_i$ samples: `fan_system`, then $(D^T D + \lambda I) h = D^T f$
    is solved and $\sum h$ taken. Returns the mean over batches.
    """
    pdfs = jnp.asarray(pdfs)
    gram, rhs = fan_system(pdfs, f, counts)
    gram = gram + ridge * jnp.eye(gram.shape[-1], dtype=gram.dtype)
    h = solve_alpha(gram, rhs).alpha
    return jnp.mean(jnp.sum(h, axis=-1), axis=-1)
