"""Batched alpha solves: jaxmis.solve_alpha against jnp.linalg.solve and lineax, same run.

Usage: python benchmarks/bench_solve.py [--systems 65536] [--sizes 2 3 4 8]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np

from jaxmis.solve import solve_alpha


def _time(fn, *args, repeats=30):
    jax.block_until_ready(fn(*args))  # compile
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - start)
    return best


def _lineax(A, b):
    def one(A, b):
        op = lx.MatrixLinearOperator(A, lx.positive_semidefinite_tag)
        return lx.linear_solve(op, b, lx.Cholesky(), throw=False).value

    return jax.vmap(one)(A, b)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--systems", type=int, default=65536)
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 3, 4, 8])
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(f"{args.systems} systems, float32, best of 30 after compilation ({jax.devices()[0]})")
    print("| N | jaxmis.solve_alpha (ms) | jnp.linalg.solve (ms) | lineax Cholesky (ms) |")
    print("|---|---|---|---|")
    for n in args.sizes:
        x = rng.normal(size=(args.systems, n + 3, n)).astype(np.float32)
        A = jnp.asarray(np.einsum("bsi,bsk->bik", x, x))
        b = jnp.asarray(rng.normal(size=(args.systems, n)).astype(np.float32))
        ours = _time(jax.jit(lambda A, b: solve_alpha(A, b).alpha), A, b)
        dense = _time(jax.jit(lambda A, b: jnp.linalg.solve(A, b[..., None])[..., 0]), A, b)
        lin = _time(jax.jit(_lineax), A, b)
        print(f"| {n} | {ours * 1e3:.2f} | {dense * 1e3:.2f} | {lin * 1e3:.2f} |")


if __name__ == "__main__":
    main()
