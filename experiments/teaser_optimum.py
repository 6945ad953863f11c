"""Exact per-pixel variances of the teaser's estimators for a fixed trained pmf.

With area sampling, a light technique's density on light l is `q_l / A_l` (its selection
probability over the light's area): every technique's density is constant on each light, so
every MIS weight is too, and each estimator's variance at a shading point needs only each
light's F_l = ∫ f dA and R_l = ∫ f² / k_l dA, k_l the light's sampler density (area
sampling: 1 / A_l, R_l = A_l S_l with S_l = ∫ f² dA; spherical sampling shares one k_l
between its techniques too) (Gauss–Legendre quadrature on every light, with Embree
visibility, float64). With one sample of each technique per pass (n_i = 1):

- one technique t alone: Var = Σ_l R_l / q_tl − F²;
- weights w_tl (balance, power): Var = Σ_t [Σ_l w_tl² R_l / q_tl − (Σ_l w_tl F_l)²];
- optimal: A_ik = Σ_l q_il q_kl / Σ_j q_jl, b_i = Σ_l F_l q_il / Σ_j q_jl, α = A⁺b,
  Var° = Σ_l R_l / Σ_j q_jl − αᵀb (the paper's theorem).

The ratio power / optimal is then the most that any estimator of the optimal weights can
gain over the power heuristic with these two techniques at that point; the rest of a
render's error (within-light variation of f, the pixel footprint) no weighting removes.
Points: the camera rays through the centres of `--pixels` random lit pixels of the study's
film; the pmf: `train_selection` with the study's settings and seed 0 (the pmf of the seed-0
renders).

`--grid` evaluates the same points under other trained pmfs (the conditions under which the
paper's trained selection may differ from the study's): training passes `GRID_TRAINING`,
tiles `GRID_TILES`, floors `GRID_FLOORS`, and the *oracle* pmf, each point's exact shares
F_l / F (infinite training per pixel), with the same floors. For each: power / optimal and
balance / optimal pooled over the points and their median, and trained alone / optimal.

`--film` instead evaluates every pixel of the film at the fixed camera ray of
`teaser_study.py --fixed-camera` (pass 0 of seed 0: a random point of each pixel, not its
centre; a pixel that sees a light has no variance) for the trained pmfs of seeds
0..`--seeds`-1 (`--pair`, `--training`, `--tile`, `--floor`, trained as those renders do),
pooled as the relMSE (variance / (value² + EPS), channel mean, over the pixels); the
integrals are kept in `--integrals` (npz) for the next pmf. With `--renders` (that study's
results), the renders' errors against the exact values, region by region (every pixel,
those that see no light, away from the lights, the worst 1 %), and the check of the exact
variances: Σ error / Σ exact variance and its z over `--check-pixels` random lit pixels and
over the film. `--sample-block B` does the same for the jittered camera on one random
pixel per B x B block (`jittered_sample`).

Writes `<out>/optimum.json` (and `<out>/optimum-grid.json` with `--grid`;
`<out>/optimum-film-<pair>-<training>-floor<floor>.json` with `--film`,
`optimum-jittered-block<B>-...` with `--sample-block`).
Usage: python experiments/teaser_optimum.py [--pixels 16] [--grid]
       python experiments/teaser_optimum.py --film [--pair AU] [--training 128] [--floor 0.1]
           [--renders results/teaser-fixed-camera --render-methods POWER OPTIMAL]
           [--sample-block 4]
"""

import argparse
from pathlib import Path

import jax.numpy as jnp
import numpy as np
from paper_report import image_of
from scipy.ndimage import binary_dilation
from teaser_report import LIGHT_RING
from teaser_scene import emitter_pixels, teaser_hall
from teaser_study import AU, SU
from tqdm import tqdm

from jaxmis import io as jio
from jaxmis.render.passes import CAMERA_DIMS, FIXED_JITTER_SEED
from jaxmis.render.render import RenderConfig, prepare
from jaxmis.render.rng import uniforms
from jaxmis.render.selection import LUMINANCE, train_selection

ROOT = Path(__file__).resolve().parents[1]
NODES = 24  # Gauss-Legendre nodes per side of each light
SUB = 4  # camera rays per side of a pixel's footprint (`jittered_sample`)
CHECK_SEED = 3  # draws `film`'s check pixels
SAMPLE_SEED = 4  # draws `jittered_sample`'s pixels
EPS = 1e-2  # the relMSE's (teaser_report.py, paper_report.py)
GRID_TRAINING = (8, 32, 128)
GRID_TILES = (1, 4, 8, 16)
GRID_FLOORS = (0.0, 0.1)
SIMULATED_TILES = (4, None)  # None: the oracle


def quadrature_nodes():
    """`(u [N], v [N], w [N])`: the Gauss-Legendre product rule on the unit square (`NODES`
    per side), weights summing to 1."""
    g, w = np.polynomial.legendre.leggauss(NODES)
    g, w = (g + 1) / 2, w / 2
    uu, vv = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    return uu, vv, np.outer(w, w).ravel()


def scene_lights(scene) -> list[tuple]:
    """Per rectangle light: `(corner, edge 1, edge 2, emitting side's unit normal,
    radiance [3])`."""
    lights = []
    for s in scene.shapes:
        if s.mesh is not None and s.emitter is not None:
            v = s.mesh.vertices
            a, b, c = v[s.mesh.faces[0]]
            nl = np.cross(b - a, c - a)
            lights.append((v[0], v[1] - v[0], v[3] - v[0], nl / np.linalg.norm(nl),
                           np.asarray(s.emitter.radiance)))
    return lights


def light_integrals(tracer, x, n, rho, lights):
    """`(F [L, 3], S [L, 3], A [L], f [L, N, 3], w [N])` at point `x` (normal `n`, diffuse
    albedo `rho`): f at each light's `N` quadrature nodes, of weights `w` (sum 1)."""
    uu, vv, ww = quadrature_nodes()
    F, S, A, values = [], [], [], []
    for p0, e1, e2, nl, radiance in lights:
        y = p0 + uu[:, None] * e1 + vv[:, None] * e2
        area = np.linalg.norm(np.cross(e1, e2))
        d = y - x
        dist = np.linalg.norm(d, axis=1)
        wdir = d / dist[:, None]
        cos_x = np.maximum(wdir @ n, 0.0)
        cos_l = np.maximum(-(wdir @ nl), 0.0)
        origin = x + tracer.epsilon * n
        to = y - origin
        reach = np.linalg.norm(to, axis=1)
        seen = ~tracer.triangles_occluded(
            np.repeat(origin[None], len(y), 0).astype(np.float32),
            (to / reach[:, None]).astype(np.float32),
            (reach - 2 * tracer.epsilon).astype(np.float32))
        f = (radiance[None] * rho[None] / np.pi
             * (cos_x * cos_l / dist**2 * seen)[:, None])  # [N, 3], area measure
        F.append(area * (ww[:, None] * f).sum(0))
        S.append(area * (ww[:, None] * f**2).sum(0))
        A.append(area)
        values.append(f)
    return np.array(F), np.array(S), np.array(A), np.array(values), ww


def film_integrals(tracer, x, n, rho, lights, chunk: int = 64, progress: bool = True):
    """`light_integrals`' `(F [P, L, 3], S [P, L, 3], A [L])` at `P` points at once, and
    `R [P, L, 3]` = ∫ f² / k dA for spherical sampling (k = cos_l / (d² Ω), Ω the light's
    solid angle, by the same rule): per chunk of `chunk` points one Embree call traces every
    shadow ray of every light's nodes that faces both the point and the light (the others
    carry f = 0)."""
    uu, vv, ww = quadrature_nodes()
    corner, e1, e2, nl, radiance = (np.array(a) for a in zip(*lights))
    area = np.linalg.norm(np.cross(e1, e2), axis=1)
    y = (corner[:, None] + uu[None, :, None] * e1[:, None]
         + vv[None, :, None] * e2[:, None])  # [L, N, 3]
    F = np.zeros((len(x), len(lights), 3))
    S, R = np.zeros_like(F), np.zeros_like(F)
    for start in tqdm(range(0, len(x), chunk), desc="quadrature", unit="chunk",
                      disable=not progress):
        xs, ns = x[start:start + chunk].T, n[start:start + chunk].T
        d = [y[None, ..., i] - xs[i][:, None, None] for i in range(3)]  # [p, L, N] each
        dist2 = d[0] ** 2 + d[1] ** 2 + d[2] ** 2
        cos_x = sum(d[i] * ns[i][:, None, None] for i in range(3))
        cos_l = -sum(d[i] * nl[None, :, None, i] for i in range(3))
        g = np.maximum(cos_x, 0.0) * np.maximum(cos_l, 0.0) / dist2**2  # f's geometric factor
        facing = np.nonzero(g > 0)
        # shadow rays from the offset point (`light_integrals`' origin) to each node
        to = np.stack([d[i][facing] - tracer.epsilon * ns[i][facing[0]] for i in range(3)], 1)
        reach = np.sqrt((to**2).sum(-1))
        origin = (xs.T + tracer.epsilon * ns.T)[facing[0]]
        blocked = tracer.triangles_occluded(origin.astype(np.float32),
                                            (to / reach[:, None]).astype(np.float32),
                                            (reach - 2 * tracer.epsilon).astype(np.float32))
        g[tuple(i[blocked] for i in facing)] = 0.0
        c = radiance[None] * rho[start:start + chunk, None] / np.pi  # [p, L, 3]
        F[start:start + chunk] = (area[None] * (g @ ww))[..., None] * c
        S[start:start + chunk] = (area[None] * (g**2 @ ww))[..., None] * c**2
        solid = np.abs(cos_l) / dist2**1.5  # the solid angle's integrand
        over_k = np.where(g > 0, g**2 / np.where(g > 0, solid, 1.0), 0.0)
        R[start:start + chunk] = (area[None] ** 2 * (solid @ ww) * (over_k @ ww))[
            ..., None] * c**2
    return F, S, area, R


def pixel_variances(F, R, q):
    """Per-pass variances `[P, 3]` of each estimator at `P` points whose techniques share
    one sampler per light (density q_tl k_l(y), so every MIS weight is constant on a
    light): `F` `[P, L, 3]` each light's ∫ f dA, `R` its ∫ f² / k dA (area sampling, k =
    1 / A: A·S), `q` `[P, T, L]` the techniques' pmfs; and optimal's α `[P, T, 3]`, the
    totals `[P, 3]`. A technique alone that never samples a light with f > 0 is biased:
    inf."""
    total = F.sum(1)
    qs = q.sum(1)  # [P, L]
    inv_q = np.where(q > 0, 1.0 / np.where(q > 0, q, 1.0), 0.0)  # 0 where q = 0
    out = {}
    for t in range(q.shape[1]):
        misses = np.any((q[:, t] == 0) & np.any(F > 0, -1), 1)
        out[f"alone {t}"] = np.where(misses[:, None], np.inf,
                                     (R * inv_q[:, t, :, None]).sum(1) - total**2)
    for name, beta in (("balance", 1.0), ("power", 2.0)):
        wts = q**beta / np.maximum((q**beta).sum(1, keepdims=True), 1e-300)
        out[name] = sum((R * (wts[:, t] ** 2 * inv_q[:, t])[..., None]).sum(1)
                        - (wts[:, t, :, None] * F).sum(1) ** 2 for t in range(q.shape[1]))
    share = q / qs[:, None]
    a_mat = np.einsum("pil,pkl->pik", q, share)
    b = np.einsum("plc,pil->pic", F, share)  # [P, T, 3]
    alpha = np.linalg.pinv(a_mat, rcond=np.finfo(float).eps * q.shape[1]) @ b
    out["optimal"] = (R / qs[..., None]).sum(1) - (alpha * b).sum(1)
    return out, alpha, total


def variances(F, S, A, q):
    """`pixel_variances` at one point (`F`, `S` `[L, 3]`, `q` `[T, L]`): variances `[3]`."""
    out, alpha, total = pixel_variances(F[None], (S * A[:, None])[None], q[None])
    return {k: v[0] for k, v in out.items()}, alpha[0], total[0]


def camera_points(scene, prepared, pixels, jitter) -> dict:
    """The surface points of the camera rays through `pixels` [P] at sub-pixel `jitter`
    [P, 2]: `x` [P, 3], the geometric normal `n` facing the camera, the diffuse albedo
    `rho` [P, 3], the shape's index `shape` into `scene.shapes`' meshes (-1: a miss),
    `emitter` (the ray sees a light) and its radiance `emitted` [P, 3]."""
    meshes = [s for s in scene.shapes if s.mesh is not None]
    source = np.concatenate([np.full(len(s.mesh.faces), k) for k, s in enumerate(meshes)])
    o, d = (np.asarray(a, np.float64) for a in prepared.camera.generate_rays(
        np.asarray(pixels), np.asarray(jitter)))
    hit = prepared.tracer.closest_hit(o.astype(np.float32), d.astype(np.float32))
    seen = hit.prim >= 0
    x = o + np.where(seen, hit.t, 0.0)[:, None] * d
    n = prepared.tracer.normals(hit.prim, x)
    n = np.where(((n * d).sum(-1) > 0)[:, None], -n, n)
    shape = np.where(seen, source[np.maximum(hit.prim, 0)], -1)
    rho = np.array([np.broadcast_to(np.asarray(s.material.reflectance, float), 3)
                    for s in meshes])
    emitted = np.array([np.broadcast_to(np.asarray(s.emitter.radiance if s.emitter else 0.0,
                                                   float), 3) for s in meshes])
    emitter = seen & np.array([s.emitter is not None for s in meshes])[np.maximum(shape, 0)]
    return {"x": x, "n": n, "rho": np.where(seen[:, None], rho[shape], 0.0), "shape": shape,
            "emitter": emitter, "emitted": np.where(emitter[:, None], emitted[shape], 0.0)}


def lit_points(scene, prepared, count: int) -> list[dict]:
    """`count` random lit pixels' centre points: pixel, shape, and each light's F, S, A."""
    names = [s.name for s in scene.shapes if s.mesh is not None]
    lights = scene_lights(scene)
    rng = np.random.default_rng(1)
    points = []
    while len(points) < count:
        pixel = int(rng.integers(0, scene.sensor.width * scene.sensor.height))
        pt = camera_points(scene, prepared, np.array([pixel]), np.full((1, 2), 0.5))
        if pt["shape"][0] < 0 or pt["emitter"][0]:
            continue
        F, S, A, f, w = light_integrals(prepared.tracer, pt["x"][0], pt["n"][0],
                                        pt["rho"][0], lights)
        if np.all(F.sum(0) > 0):
            points.append({"pixel": pixel, "shape": names[pt["shape"][0]], "F": F, "S": S,
                           "A": A, "f_nodes": f, "w_nodes": w})
    return points


def point_rows(points, pmf_of) -> list[dict]:
    """Relative variances of every estimator at every point; `pmf_of(point)` the trained
    technique's pmf [L] there (the partner selects uniformly)."""
    rows = []
    for pt in points:
        F, S, A = pt["F"], pt["S"], pt["A"]
        trained = pmf_of(pt)
        q = np.stack([trained, np.full(len(F), 1.0 / len(F))])
        var, alpha, total = variances(F, S, A, q)
        rel = {k: float(np.mean(v / total**2)) for k, v in var.items()}
        rows.append({"pixel": pt["pixel"], "shape": pt["shape"], "F": total.tolist(),
                     "relative_variance": rel,
                     "relmse_variance": {k: float(np.mean(v / (total**2 + EPS)))
                                         for k, v in var.items()},
                     "power_over_optimal": rel["power"] / rel["optimal"],
                     "balance_over_optimal": rel["balance"] / rel["optimal"],
                     "alpha_over_F": (alpha / total).mean(1).tolist(),
                     "trained_zero_lights_lit": int(np.sum((trained == 0)
                                                           & np.any(F > 0, 1)))})
    return rows


def simulated_direct(pt, q, passes: int, replicates: int, rng, split: bool) -> np.ndarray:
    """Mean squared error [3] of the direct estimator (Σα̂ of `passes` passes, one sample of
    each technique per pass) at point `pt`, over `replicates` simulated renders: a sample
    picks a light by its technique's pmf `q` [T, L] and a quadrature node of the light by
    its weight (the node set standing in for the uniform area density; its exact integral
    is `pt["F"]`, so the error is against the same value). `split`: as the renderer's
    default densities (`RenderConfig.densities = 'split'`), a sample of zero integrand
    (occluded, or behind the tangent plane) carries only its own technique's density."""
    f_nodes, w_nodes, area = pt["f_nodes"], pt["w_nodes"], pt["A"]
    num_t, num_l = q.shape
    shape = (replicates, passes)
    a_hat = np.zeros((replicates, num_t, num_t))
    b_hat = np.zeros((replicates, num_t, 3))
    for t in range(num_t):
        light = rng.choice(num_l, size=shape, p=q[t] / q[t].sum())
        node = rng.choice(len(w_nodes), size=shape, p=w_nodes)
        f = f_nodes[light, node]  # [R, n, 3]
        dens = q[:, light] / area[light]  # [T, R, n]
        if split:
            dens = np.where((np.arange(num_t)[:, None, None] == t)
                            | np.any(f > 0, -1)[None], dens, 0.0)
        d = dens.sum(0)
        a_hat += np.einsum("irn,krn->rik", dens, dens / d**2)
        b_hat += np.einsum("irn,rnc->ric", dens / d**2, f)
    alpha = np.stack([np.linalg.lstsq(a, b, rcond=None)[0] for a, b in zip(a_hat, b_hat)])
    return ((alpha.sum(1) - pt["F"].sum(0)) ** 2).mean(0)


def pooled(rows, num: str, den: str = "optimal", key="relative_variance") -> float:
    """Σ over the points of one estimator's relative variance over another's."""
    return float(sum(r[key][num] for r in rows) / sum(r[key][den] for r in rows))


def summarize(rows) -> dict:
    """Power / optimal over the points: pooled relative variances (var / F²), the pooled
    relMSE measure (var / (F² + EPS), as the study's report) and the per-point ratios."""
    ratios = np.array([r["power_over_optimal"] for r in rows])
    return {"mean": float(ratios.mean()), "median": float(np.median(ratios)),
            "min": float(ratios.min()), "max": float(ratios.max()),
            "pooled": pooled(rows, "power"),
            "pooled_relmse": pooled(rows, "power", key="relmse_variance")}


def trained_pmf(scene, passes: int, tile: int, seed: int = 0, camera_jitter: bool = True,
                techniques=AU) -> np.ndarray:
    """The trained pmf [P, L] of floor 0 (a floor φ mixes it linearly with 1 / L) that a
    render of `techniques` and `seed` trains (`camera_jitter` off: a fixed-camera
    render's)."""
    config = RenderConfig(techniques=techniques, selection_floor=0.0, selection_tile=tile,
                          selection_training=passes, camera_jitter=camera_jitter)
    return train_selection(prepare(scene, config), passes=passes, tile=tile, floor=0.0,
                           seed=seed, chunk_pixels=1 << 16).pmf


def with_floor(pmf: np.ndarray, floor: float) -> np.ndarray:
    return (1 - floor) * pmf + floor / pmf.shape[-1]


def oracle_pmf(pt) -> np.ndarray:
    """The point's exact light shares F_l / F (luminance)."""
    c = pt["F"] @ LUMINANCE
    return c / c.sum()


def grid(scene, points, simulate: dict | None) -> list[dict]:
    """Power / optimal (and balance, trained alone) pooled over the points for every pmf of
    the grid; with `simulate` (passes, replicates), for tiles `SIMULATED_TILES` and the
    oracle, also power's exact error over the direct estimator's simulated one (relMSE
    measure, pooled) at that many passes, with split and with true densities."""
    out = []
    conditions = [(f"trained {n} passes, tile {t}", n, t)
                  for n in GRID_TRAINING for t in GRID_TILES] + [("oracle", None, None)]
    for name, passes, tile in tqdm(conditions, desc="pmfs"):
        pmf = None if passes is None else trained_pmf(scene, passes, tile)
        for floor in GRID_FLOORS:
            def pmf_of(pt, pmf=pmf, floor=floor):
                base = oracle_pmf(pt) if pmf is None else pmf[pt["pixel"]]
                return with_floor(base, floor)
            rows = point_rows(points, pmf_of)
            alone = [r for r in rows if np.isfinite(r["relative_variance"]["alone 0"])]
            simulated = None
            if simulate and (tile in SIMULATED_TILES):
                # power is unbiased: its error is its exact variance over the passes
                power, simulated = 0.0, {}
                for pt, r in zip(points, rows):
                    power += r["relmse_variance"]["power"] / simulate["passes"]
                for mode in ("split", "true"):
                    rng = np.random.default_rng(2)
                    direct = 0.0
                    for pt in points:
                        q = np.stack([pmf_of(pt), np.full(len(pt["F"]), 1.0 / len(pt["F"]))])
                        direct += float(np.mean(simulated_direct(
                            pt, q, simulate["passes"], simulate["replicates"], rng,
                            split=mode == "split") / (pt["F"].sum(0) ** 2 + EPS)))
                    simulated[mode] = power / direct
            out.append({"pmf": name, "training": passes, "tile": tile, "floor": floor,
                        "power_over_optimal": summarize(rows),
                        "balance_over_optimal_pooled": pooled(rows, "balance"),
                        "trained_alone_over_optimal_pooled": (
                            pooled(alone, "alone 0") if len(alone) == len(rows) else None),
                        "uniform_alone_over_optimal_pooled": pooled(rows, "alone 1"),
                        "negative_alpha_uniform": sum(r["alpha_over_F"][1] < 0 for r in rows),
                        "power_over_simulated_direct_pooled_relmse": simulated,
                        "optimal_relative_variance_pooled": float(np.mean(
                            [r["relative_variance"]["optimal"] for r in rows]))})
            print(f"{name}, floor {floor}: power/optimal {out[-1]['power_over_optimal']}")
    return out


def fixed_jitter(pixels: np.ndarray) -> np.ndarray:
    """The sub-pixel positions `[P, 2]` of a fixed-camera render's rays
    (`RenderConfig.camera_jitter` off: pass 0 of seed 0, the same in every render)."""
    return np.stack([np.asarray(u, np.float64) for u in uniforms(
        FIXED_JITTER_SEED, 0, jnp.asarray(pixels, jnp.int32), CAMERA_DIMS, jnp.float32)], -1)


def film_integrals_cached(scene, path: Path) -> dict:
    """Every pixel's fixed-camera point and its lights' `F`, `S` (`film_integrals`), kept in
    `path` (npz; recomputed when its resolution or `NODES` differ)."""
    width, height = scene.sensor.width, scene.sensor.height
    key = np.array([width, height, NODES, 2])  # 2: with R
    if path.exists():
        cached = dict(np.load(path))
        if np.array_equal(cached["key"], key):
            return cached
    prepared = prepare(scene, RenderConfig(techniques=AU, camera_jitter=False))
    pixels = np.arange(width * height)
    pts = camera_points(scene, prepared, pixels, fixed_jitter(pixels))
    surface = (pts["shape"] >= 0) & ~pts["emitter"]
    F = np.zeros((len(pixels), len(scene_lights(scene)), 3))
    S = np.zeros_like(F)
    R = np.zeros_like(F)
    F[surface], S[surface], area, R[surface] = film_integrals(prepared.tracer, pts["x"][surface],
                                                  pts["n"][surface], pts["rho"][surface],
                                                  scene_lights(scene))
    out = {"key": key, "F": F, "S": S, "R": R, "A": area, "emitter": pts["emitter"],
           "emitted": pts["emitted"]}
    with jio.atomic_path(path) as tmp:
        np.savez(tmp, **out)
    return out


def film_relative_variances(film: dict, pmf: np.ndarray, spp: int, method: str) -> dict:
    """Per pixel `[P]`: each estimator's variance at `spp` passes over (value² + EPS), the
    channels' mean, as the relMSE pools a render's error, with the trained pmf `pmf` and the
    uniform one, both of sampling `method` ('area' or 'spherical'); a pixel that sees a
    light has none (the renderer returns its radiance)."""
    q = np.stack([pmf, np.full_like(pmf, 1.0 / pmf.shape[1])], 1)
    R = film["S"] * film["A"][:, None] if method == "area" else film["R"]
    var, _, total = pixel_variances(film["F"], R, q)
    value = np.where(film["emitter"][:, None], film["emitted"], total)
    return {name: np.where(film["emitter"], 0.0, (v / (value**2 + EPS)).mean(-1) / spp)
            for name, v in var.items()}


def pooled_ratios(rv: dict, where: np.ndarray) -> dict:
    """Power, balance and each technique alone over optimal, pooled over `where`."""
    opt = rv["optimal"][where].sum()
    return {f"{name}_over_optimal": float(rv[name][where].sum() / opt)
            for name in ("power", "balance", "alone 0", "alone 1")}


def render_errors(folder: Path, value: np.ndarray, seeds, pixels=slice(None)) -> np.ndarray:
    """`[seeds, P]`: each seed's render's squared error at `pixels` against the pixel
    values `value` `[P, 3]`, over (value² + EPS), the channels' mean."""
    maps = []
    for seed in seeds:
        path = next((folder / f"seed{seed}{ext}" for ext in (".exr", ".npy")
                     if (folder / f"seed{seed}{ext}").exists()), None)
        if path is None:
            raise SystemExit(f"{folder}: no seed{seed}.exr or .npy render")
        image = image_of(path)[0].reshape(-1, 3)[pixels]
        maps.append(((image - value) ** 2 / (value**2 + EPS)).mean(-1))
    return np.array(maps)


def agreement(errors: np.ndarray, expected: np.ndarray) -> dict:
    """Renders' errors `[S, K]` against their exact expectations `[S, K]` (independent
    terms): Σ errors / Σ expected and z = (Σ errors − Σ expected) / se, se² = Σ (error −
    expected)² (each term's variance, estimated)."""
    diff = errors - expected
    return {"terms": int(errors.size), "ratio": float(errors.sum() / expected.sum()),
            "z": float(diff.sum() / np.sqrt((diff**2).sum()))}


def film(scene, args, settings) -> dict:
    """The exact per-pixel optimum over the whole film (fixed camera), pooled as the
    fixed-camera render's relMSE, per seed's pmf; with `--renders`, against those renders."""
    width, height = scene.sensor.width, scene.sensor.height
    data = film_integrals_cached(scene, args.integrals or (
        args.out / f"film-integrals-{width}x{height}.npz"))
    shaded = ~emitter_pixels(scene).ravel()
    sets = {"every pixel": np.ones(width * height, bool), "shaded": shaded,
            "away from the lights": ~binary_dilation(~shaded.reshape(height, width),
                                                    iterations=LIGHT_RING).ravel()}
    seeds = range(args.seeds)
    exact = []
    techniques = {"AU": AU, "SU": SU}[args.pair]
    for seed in tqdm(seeds, desc="pmfs"):
        pmf = with_floor(trained_pmf(scene, args.training, args.tile, seed, False,
                                     techniques), args.floor)
        exact.append(film_relative_variances(data, pmf, args.spp,
                                             techniques[0].split("@")[0]))
    record = {"settings": settings, "pixels": width * height,
              "set_sizes": {k: int(v.sum()) for k, v in sets.items()},
              "exact": {name: [pooled_ratios(rv, where) for rv in exact]
                        for name, where in sets.items()}}
    if args.renders is None:
        return record
    value = np.where(data["emitter"][:, None], data["emitted"], data["F"].sum(1))
    errors = {m: render_errors(args.renders / "equal-spp" / folder, value, seeds)
              for m, folder in zip(("power", "optimal"), args.render_methods)}
    expected = {m: np.array([rv[m] for rv in exact]) for m in errors}
    # the worst 1 % of shaded pixels by power's render error (teaser_mix.py's), and by its
    # exact variance
    power_map = np.where(shaded, errors["power"].mean(0), -np.inf)
    worst = {"by the renders' power error": np.argsort(-power_map)[:int(0.01 * shaded.sum())],
             "by power's exact variance": np.argsort(-np.where(
                 shaded, expected["power"].mean(0), -np.inf))[:int(0.01 * shaded.sum())]}
    rng = np.random.default_rng(CHECK_SEED)
    lit = np.nonzero(shaded & (data["F"].sum((1, 2)) > 0))[0]
    sample = rng.choice(lit, args.check_pixels, replace=False)
    regions = {**sets, **{f"worst 1 % {k}": np.isin(np.arange(width * height), v)
                          for k, v in worst.items()}}
    record["exact"].update({f"worst 1 % {k}": [pooled_ratios(rv, regions[f"worst 1 % {k}"])
                                               for rv in exact] for k in worst})
    record["render"] = {
        name: {"power_over_optimal": [float(p[where].sum() / o[where].sum())
                                      for p, o in zip(errors["power"], errors["optimal"])],
               "exact_power_over_optimal": [float(p[where].sum() / o[where].sum())
                                            for p, o in zip(expected["power"],
                                                            expected["optimal"])],
               "optimal_render_over_exact": [float(e[where].sum() / x[where].sum()) for e, x
                                             in zip(errors["optimal"], expected["optimal"])],
               "power_render_over_exact": [float(e[where].sum() / x[where].sum()) for e, x
                                           in zip(errors["power"], expected["power"])],
               "optimal_relmse_share": float(np.mean([
                   e[where].sum() / e[shaded].sum() for e in errors["optimal"]]))}
        for name, where in regions.items()}
    record["check"] = {
        "pixels": int(args.check_pixels), "seed": CHECK_SEED,
        **{f"{m} at {args.check_pixels} random lit pixels": agreement(
            errors[m][:, sample], expected[m][:, sample]) for m in errors},
        **{f"{m} at every pixel": agreement(errors[m], expected[m]) for m in errors}}
    return record


def jittered_sample(scene, args, settings) -> dict:
    """The exact optimum of the jittered camera on a stratified sample of pixels: one
    random pixel of every `--sample-block`² block (equal weights), each pixel's footprint
    by the midpoint rule of `SUB`² camera rays (`emitter_pixels`' grid). The pmf is
    constant over a pixel, so every weight still is constant per light and the variances
    of `pixel_variances` hold with F and R averaged over the footprint (the joint domain
    of camera ray and light point). Pixels with a sub-ray that sees a light are left out
    (`emitter_pixels`); with `--renders` (a jittered study's results), their errors against
    its reference (its own error subtracted) at the same pixels."""
    width, height = scene.sensor.width, scene.sensor.height
    block = args.sample_block
    rng = np.random.default_rng(SAMPLE_SEED)
    rows, cols = np.meshgrid(np.arange(0, height, block), np.arange(0, width, block),
                             indexing="ij")
    pixels = ((rows.ravel() + rng.integers(0, block, rows.size)) * width
              + cols.ravel() + rng.integers(0, block, rows.size))
    pixels = np.sort(pixels[~emitter_pixels(scene, SUB).ravel()[pixels]])
    g = (np.arange(SUB) + 0.5) / SUB
    jitter = np.tile(np.stack(np.meshgrid(g, g), -1).reshape(-1, 2), (len(pixels), 1))
    prepared = prepare(scene, RenderConfig(techniques=AU))
    pts = camera_points(scene, prepared, np.repeat(pixels, SUB * SUB), jitter)
    F, S, area, R = film_integrals(prepared.tracer, pts["x"], pts["n"], pts["rho"],
                                   scene_lights(scene))
    footprint = {"F": F.reshape(len(pixels), SUB * SUB, *F.shape[1:]).mean(1),
                 "S": S.reshape(len(pixels), SUB * SUB, *S.shape[1:]).mean(1),
                 "R": R.reshape(len(pixels), SUB * SUB, *R.shape[1:]).mean(1), "A": area,
                 "emitter": np.zeros(len(pixels), bool),
                 "emitted": np.zeros((len(pixels), 3))}
    away = ~binary_dilation(emitter_pixels(scene, SUB), iterations=LIGHT_RING).ravel()[pixels]
    sets = {"shaded": np.ones(len(pixels), bool), "away from the lights": away}
    exact = []
    for seed in tqdm(range(args.seeds), desc="pmfs"):
        pmf = with_floor(trained_pmf(scene, args.training, args.tile, seed), args.floor)
        exact.append(film_relative_variances(footprint, pmf[pixels], args.spp, "area"))
    record = {"settings": settings, "pixels": int(len(pixels)), "block": block,
              "sub_rays": SUB * SUB, "set_sizes": {k: int(v.sum()) for k, v in sets.items()},
              "exact": {name: [pooled_ratios(rv, where) for rv in exact]
                        for name, where in sets.items()}}
    if args.renders is not None:
        chunks = np.stack([np.load(p) for p in sorted(
            (args.renders / "reference").glob("chunk*.npy"))]).reshape(-1, width * height, 3)
        ref = chunks.mean(0)[pixels]
        own = (chunks.var(0, ddof=1)[pixels] / len(chunks) / (ref**2 + EPS)).mean(-1)
        errors = {m: render_errors(args.renders / "equal-spp" / folder, ref, range(args.seeds),
                                   pixels) - own
                  for m, folder in zip(("power", "optimal"), args.render_methods)}
        expected = {m: np.array([rv[m] for rv in exact]) for m in errors}
        record["render"] = {name: {
            "power_over_optimal": [float(p[w].sum() / o[w].sum())
                                   for p, o in zip(errors["power"], errors["optimal"])],
            "optimal_render_over_exact": [float(e[w].sum() / x[w].sum())
                                          for e, x in zip(errors["optimal"], expected["optimal"])],
            "power_render_over_exact": [float(e[w].sum() / x[w].sum())
                                        for e, x in zip(errors["power"], expected["power"])]}
            for name, w in sets.items()}
    return record


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pixels", type=int, default=16)
    parser.add_argument("--resolution", default="256x256")
    parser.add_argument("--tile", type=int, default=4)
    parser.add_argument("--training", type=int, default=8)
    parser.add_argument("--grid", action="store_true",
                        help="also the grid of training passes, tiles, floors and the oracle")
    parser.add_argument("--simulate", type=int, default=0, metavar="R",
                        help="with --grid: R simulated renders of the direct estimator per "
                        "point at --spp passes")
    parser.add_argument("--spp", type=int, default=20)
    parser.add_argument("--film", action="store_true",
                        help="instead: every pixel of the film (fixed camera) for the pmfs of "
                        "seeds 0..--seeds-1 (--training, --tile, --floor)")
    parser.add_argument("--floor", type=float, default=0.0, help="with --film")
    parser.add_argument("--pair", choices=("AU", "SU"), default="AU",
                        help="with --film: area@ or spherical@ trained + uniform")
    parser.add_argument("--seeds", type=int, default=4, help="with --film")
    parser.add_argument("--renders", type=Path, default=None,
                        help="with --film: teaser_study.py --fixed-camera results to compare")
    parser.add_argument("--render-methods", nargs=2, default=("power AU", "optimal AU"),
                        metavar=("POWER", "OPTIMAL"), help="with --renders")
    parser.add_argument("--check-pixels", type=int, default=300, help="with --renders")
    parser.add_argument("--sample-block", type=int, default=0, metavar="B",
                        help="with --film: instead, the jittered camera on one random pixel "
                        "per B x B block (--renders: a jittered study's results)")
    parser.add_argument("--integrals", type=Path, default=None,
                        help="with --film: the per-pixel integrals' cache (npz; default "
                        "OUT/film-integrals-WxH.npz)")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "teaser")
    args = parser.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    scene = teaser_hall(width, height)
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    if args.film:
        name = f"optimum-film-{args.pair}-{args.training}-floor{args.floor:g}.json"
        if args.sample_block:
            if args.pair != "AU":
                raise SystemExit("--sample-block: only with --pair AU")
            name = name.replace("film", f"jittered-block{args.sample_block}")
            record = jittered_sample(scene, args, settings)
        else:
            record = film(scene, args, settings)
        record["run"] = jio.run_metadata(seed=SAMPLE_SEED if args.sample_block else CHECK_SEED,
                                         config=settings | {"pmf_seeds": list(range(args.seeds))})
        jio.write_json(args.out / name, record)
        return print(args.out / name)
    points = lit_points(scene, prepare(scene, RenderConfig(
        techniques=("area@trained", "area@uniform"), selection_floor=0.0)), args.pixels)
    pmf = trained_pmf(scene, args.training, args.tile)
    rows = point_rows(points, lambda pt: pmf[pt["pixel"]])
    summary = {"pixels": len(rows), "power_over_optimal": summarize(rows),
               "settings": settings, "rows": rows}
    jio.write_json(args.out / "optimum.json", summary)
    print(summary["power_over_optimal"])
    if args.grid:
        jio.write_json(args.out / "optimum-grid.json",
                       {"pixels": len(points), "settings": settings,
                        "grid": grid(scene, points, {"passes": args.spp,
                                                     "replicates": args.simulate}
                                     if args.simulate else None)})


if __name__ == "__main__":
    main()
