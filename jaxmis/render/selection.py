r"""Trained light selection: a light-selection pmf per pixel, learned in training passes.

Light selection `'trained'` first renders `RenderConfig.selection_training` passes with
uniform selection and estimates every light's contribution to every pixel: each sample's
balance-heuristic term $f / \sum_i p_i$ (luminance), attributed to the light it reached (the
selected light for light samples, the emitter hit for BSDF samples). Summed over the
techniques this is an unbiased estimate of each light's share of the pixel, whichever
technique sees the light better. The estimates are pooled over tiles of
`selection_tile` × `selection_tile` pixels, and a tile's pmf is

$$ p_l = (1 - \phi)\, c_l / \textstyle\sum_j c_j + \phi / L, $$

with the defensive floor $\phi$ = `selection_floor` (a tile that saw no light keeps the
uniform pmf). Every light keeps probability at least $\phi / L$ everywhere, so the main
passes, which select and evaluate densities with their pixel's pmf, stay unbiased.

The training samples are discarded (the strategies' per-pixel systems assume one set of
densities per technique); they draw pass indices from `TRAINING_PASS0` on, disjoint from
every render's passes, so the pmf is independent of the main samples and reproducible from
the seed. Their time counts in the render's wall time and time budget.
"""

import time
from typing import NamedTuple

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .integrator import BSDF, closest_slots
from .passes import MIN_DEVICE_PIXELS, trace_pass
from .prepare import PreparedScene

#: pass indices of the training passes (renders use 0, 1, ...; the warm-up pass lies below)
TRAINING_PASS0 = 2**30
#: a trained pmf has one probability per pixel and light; scenes with more lights (a mesh
#: emitter is one light per triangle) are refused
MAX_TRAINED_LIGHTS = 64
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709, as `vec.luminance`


class TrainedSelection(NamedTuple):
    pmf: np.ndarray  # [P, L] float64, rows sum to 1
    stats: dict  # passes, tile, floor, seconds, compile_seconds, phase_seconds


def check_trainable(prepared: PreparedScene) -> None:
    """Raise unless trained light selection applies to the prepared scene."""
    tech = prepared.techniques
    if all(name == BSDF for name in tech.names):
        raise ValueError("light selection 'trained' needs a light technique (it learns how to "
                         "select lights for them)")
    if len(tech.light_kinds) > MAX_TRAINED_LIGHTS:
        raise ValueError(f"light selection 'trained': the scene has {len(tech.light_kinds)} "
                         f"lights (a mesh emitter is one per triangle), at most "
                         f"{MAX_TRAINED_LIGHTS}; use 'power'")


def pass_contributions(prepared: PreparedScene, sh, ev, hit_prim) -> np.ndarray:
    """`[K, L]`: each light's balance-heuristic contribution (luminance) to one pass's
    samples, from `trace_pass`'s shading, evaluation and closest hits."""
    prim_light = np.asarray(prepared.arrays.prim_light)
    closest = closest_slots(prepared.techniques, prepared.densities)
    light = np.stack([np.where(hit >= 0, prim_light[np.maximum(hit, 0)], -1) if closest[s]
                      else np.asarray(sh.light[s])
                      for s, hit in enumerate(hit_prim)],
                     axis=1)  # [K, S]
    f = np.asarray(ev.f, np.float64) @ LUMINANCE
    total = np.asarray(ev.pdfs, np.float64).sum(-1)
    value = np.where(f > 0, f / np.where(f > 0, total, 1.0), 0.0)
    out = np.zeros((light.shape[0], len(prepared.techniques.light_kinds)))
    reached = light >= 0
    np.add.at(out, (np.nonzero(reached)[0], light[reached]), value[reached])
    return out


def tile_pmf(contributions: np.ndarray, width: int, height: int, tile: int,
             floor: float) -> np.ndarray:
    """The pmf `[P, L]` of per-pixel contributions `[P, L]` pooled over `tile` × `tile`
    pixel tiles, mixed with the uniform pmf by `floor`."""
    num_lights = contributions.shape[1]
    rows = np.arange(height)[:, None] // tile * -(-width // tile) + np.arange(width) // tile
    pooled = np.zeros((rows.max() + 1, num_lights))
    np.add.at(pooled, rows.reshape(-1), contributions)
    total = pooled.sum(-1, keepdims=True)
    uniform = np.full(num_lights, 1.0 / num_lights)
    share = np.where(total > 0, pooled / np.where(total > 0, total, 1.0), uniform)
    return ((1 - floor) * share + floor * uniform)[rows.reshape(-1)]


def train_selection(prepared: PreparedScene, *, passes: int, tile: int, floor: float,
                    seed: int, chunk_pixels: int, devices: int = 1) -> TrainedSelection:
    """Run the training passes over the film (`chunk_pixels` pixels per kernel call, split
    over `devices` CPU devices) and return the trained pmf; `prepared` must have uniform
    selection."""
    cam = prepared.camera
    num_pixels = cam.num_pixels
    chunk = min(chunk_pixels, num_pixels)
    cpus = jax.devices("cpu")
    devices = max(1, min(devices, len(cpus), -(-chunk // MIN_DEVICE_PIXELS)))
    chunk = -(-chunk // devices) * devices
    split = NamedSharding(Mesh(np.array(cpus[:devices]), ("k",)), PartitionSpec("k"))
    # the last chunk repeats the last pixel (one compiled shape); only real pixels count
    chunks = [(np.minimum(np.arange(start, start + chunk), num_pixels - 1).astype(np.int32),
               min(chunk, num_pixels - start)) for start in range(0, num_pixels, chunk)]
    timing = {}

    def contributions_of(pass_index, pixels):
        sh, ev, (_, hit_prim, _) = trace_pass(prepared, prepared.arrays,
                                              jax.device_put(pixels, split), seed, pass_index,
                                              timing)
        return pass_contributions(prepared, sh, ev, hit_prim)

    compile_start = time.perf_counter()
    contributions_of(TRAINING_PASS0 - 1, chunks[0][0])  # compile on a discarded pass
    start = time.perf_counter()
    timing.clear()
    total = np.zeros((num_pixels, len(prepared.techniques.light_kinds)))
    for j in range(passes):
        for pixels, count in chunks:
            total[pixels[:count]] += contributions_of(TRAINING_PASS0 + j, pixels)[:count]
    pmf = tile_pmf(total, cam.width, cam.height, tile, floor)
    seconds = time.perf_counter() - start
    return TrainedSelection(pmf, {"passes": passes, "tile": tile, "floor": floor,
                                  "seconds": seconds,
                                  "compile_seconds": start - compile_start,
                                  "phase_seconds": timing})
