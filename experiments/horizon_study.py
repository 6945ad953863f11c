"""Exact variances of spherical + parallel MIS at one diffuse point under a square light, by
quadrature over the light: where the supplement's argument holds and where it breaks.

The point has normal n tilted by `tilt` from the vertical, the light is a square of half-size
`a` at height 1 (centre `offset` away horizontally), facing down. Over the light (an `n` x `n`
midpoint grid), with c = cos θ = n·ω: the integrand f ∝ max(c, 0); spherical p_S = 1/Ω;
parallel p_P = 1/(A_∥ c³) on the part where (y − x)·n ≥ 0.01·max|y − x| (as
`jaxmis.render.lights.sample_parallel` clips it), 0 elsewhere. Per iteration (one sample of
each technique), exactly:
- power (β = 2), balance: Σ_i Var_{p_i}(w_i f / p_i);
- optimal: ∫ f² / Σp − αᵀb with A α = b (A_ik = ∫ p_i p_k / Σp, b_i = ∫ p_i f / Σp);
- spherical alone with two samples: (∫ f²/p_S − F²) / 2.
Reported as relative variances (÷ F²) and ratios. `cut`: the tangent plane cuts the light.

Writes `results/horizon/horizon.{json,md}`.
Usage: python experiments/horizon_study.py [--grid 500] [--out results/horizon]
"""

import argparse
from pathlib import Path

import numpy as np

from jaxmis import io

HORIZON_EPS = 1e-2
SIZES = (0.1, 0.3, 1.0, 1.6)
TILTS = (0, 30, 60, 80, 89)
OFFSETS = (0.0, 1.5)


def variances(tilt: float, a: float, offset: float = 0.0, n: int = 500) -> dict:
    t = np.radians(tilt)
    normal = np.array([np.sin(t), np.cos(t), 0.0])  # tipped towards +x (towards the offset)
    g = (np.arange(n) + 0.5) / n * 2 * a - a
    x, z = np.meshgrid(g + offset, g)
    y = np.stack([x, np.ones_like(x), z], -1)  # light points, from the shading point at 0
    r = np.linalg.norm(y, axis=-1)
    dw = (1.0 / r) / r**2 * (2 * a / n) ** 2  # cos β / r² dA
    c = (y / r[..., None]) @ normal
    f = np.maximum(c, 0.0)
    p_s = np.full_like(c, 1.0 / dw.sum())
    clip = (y @ normal) >= HORIZON_EPS * r.max()
    inv_c3 = np.where(clip, np.where(clip, c, 1.0) ** -3, 0.0)
    p_p = inv_c3 / (inv_c3 * dw).sum()
    p = np.stack([p_s, p_p])
    total = p.sum(0)
    big_f = (f * dw).sum()
    A = np.einsum("iab,kab,ab->ik", p, p, dw / total)
    b = np.einsum("iab,ab->i", p, f * dw / total)
    f2 = (f**2 / total * dw).sum()
    optimal = f2 - np.linalg.solve(A, b) @ b
    balance = f2 - (b**2).sum()
    w = p**2 / (p**2).sum(0)
    safe = np.where(p > 0, p, 1.0)
    power = sum((w[i] ** 2 * f**2 / safe[i] * (p[i] > 0) * dw).sum() - ((w[i] * f) * dw).sum() ** 2
                for i in range(2))
    spherical = ((f**2 / p_s) * dw).sum() - big_f**2
    return {"tilt": tilt, "half_size": a, "offset": offset, "cut": bool((c < 0).any()),
            "power": power / big_f**2, "balance": balance / big_f**2,
            "optimal": max(optimal, 0.0) / big_f**2, "spherical_x2": spherical / 2 / big_f**2}


def markdown(rows) -> str:
    lines = ["# Spherical + parallel at one diffuse point: exact relative variances", "",
             "Per iteration (one sample of each technique); `sph x2`: spherical alone, two "
             "samples. See `experiments/horizon_study.py`.", "",
             "| offset | light half-size | tilt ° | tangent plane cuts light | power | optimal | "
             "power / optimal | sph x2 / optimal | power / balance |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ratio = lambda x: f"{x / r['optimal']:.3g}" if r["optimal"] > 0 else "inf"  # noqa: E731
        lines.append(f"| {r['offset']} | {r['half_size']} | {r['tilt']} | {r['cut']} | "
                     f"{r['power']:.3g} | {r['optimal']:.3g} | {ratio(r['power'])} | "
                     f"{ratio(r['spherical_x2'])} | {r['power'] / r['balance']:.3g} |")
    return "\n".join(lines) + "\n"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grid", type=int, default=500)
    parser.add_argument("--out", type=Path,
                        default=Path(__file__).resolve().parents[1] / "results" / "horizon")
    args = parser.parse_args()
    rows = [variances(t, a, off, args.grid) for off in OFFSETS for a in SIZES for t in TILTS]
    meta = io.run_metadata(config={"grid": args.grid, "sizes": SIZES, "tilts": TILTS,
                                   "offsets": OFFSETS, "horizon_eps": HORIZON_EPS})
    io.write_json(args.out / "horizon.json", {**meta, "rows": rows})
    text = markdown(rows)
    io.write_text(args.out / "horizon.md", text)
    print(text)


if __name__ == "__main__":
    main()
