"""The render's accumulators (per tile: strategy state, emission, non-finite counts) and their
checkpoints.

A checkpoint holds every tile's accumulators stitched into per-image arrays, so that it does
not depend on the tile size or the thread count, plus the non-finite histograms. `<path>` is
the arrays (npz), `<path>.json` what must match to resume and the number of passes; both are
written atomically, but not together: a crash between their renames leaves a new half beside
an old one. So both halves carry the pass count and a digest of the arrays and that count,
and resuming refuses a pair that disagrees, an edited count or array, and a file that is not
a jaxmis checkpoint (the npz's `checkpoint` entry marks one)."""

import dataclasses
import hashlib
import json
import zipfile
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import interrupt, io
from ..estimators import Strategy
from .integrator import SceneArrays
from .prepare import PreparedScene
from .scene import Scene

CHECKPOINT_VERSION = 2  # 2: both halves carry the pass count and a digest
MARKER = "checkpoint"  # the npz entry holding the version, pass count and digest (JSON)


def zero_tile(strategy: Strategy, counts, tile: int, dtype):
    return (strategy.init(counts, (tile,), 3, dtype), jnp.zeros((tile, 3), dtype),
            jnp.zeros(tile, jnp.int32))


class Layout(NamedTuple):
    """A tile's accumulators: tree structure, which leaves are per pixel (leading axis), and
    the image-wide leaves' shapes and dtypes."""

    tree: object
    per_pixel: list
    image: list

    @staticmethod
    def of(strategy: Strategy, counts, dtype, num_pixels: int) -> "Layout":
        return Layout.of_tiles(lambda n: zero_tile(strategy, counts, n, dtype), num_pixels)

    @staticmethod
    def of_tiles(make_tile, num_pixels: int) -> "Layout":
        """The layout of the accumulators `make_tile(pixels)` (any tree of arrays)."""
        one, two, image = (jax.eval_shape(lambda n=n: make_tile(n)) for n in (1, 2, num_pixels))
        return Layout(jax.tree.structure(one), [a.shape != b.shape for a, b in zip(
            jax.tree.leaves(one), jax.tree.leaves(two))], jax.tree.leaves(image))

    def tile_of(self, leaves, rows):
        """The accumulators of the tile of pixels `rows` from the image-wide `leaves`."""
        return jax.tree.unflatten(self.tree, [jnp.asarray(a[rows] if p else a)
                                              for a, p in zip(leaves, self.per_pixel)])

    def image_of(self, acc, order) -> list:
        """The image-wide leaves of the tiles' accumulators `acc`, whose pixels are `order`
        (then padding)."""
        tiles = [jax.tree.leaves(a) for a in acc]
        return [pixel_order(np.concatenate([np.asarray(t[i]) for t in tiles]), order) if p
                else np.asarray(tiles[0][i]) for i, p in enumerate(self.per_pixel)]


def pixel_order(a, order):
    """`a` (leading axis: the pixels `order`, then padding) in image order."""
    out = np.empty((len(order), *a.shape[1:]), a.dtype)
    out[order] = a[:len(order)]
    return out


def checkpoint_key(scene: Scene, config, prepared: PreparedScene,
                    arrays: SceneArrays) -> dict:
    """What a resumed render must share with the checkpointed one (JSON-normalised);
    `arrays`: the main passes' (with a trained selection pmf)."""
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves((arrays, prepared.camera.kernel_params(arrays.radii.dtype))):
        a = np.asarray(leaf)
        digest.update(f"{a.dtype}{a.shape}".encode())
        digest.update(np.ascontiguousarray(a).tobytes())
    strategy = config.strategy
    return json.loads(io.json_text({
        "scene": scene.name, "scene_digest": digest.hexdigest(),
        "strategy": {"name": strategy.name, **dataclasses.asdict(strategy)},
        "techniques": list(config.techniques), "technique_slots": list(prepared.techniques.labels),
        "light_selection": config.light_selection, "seed": config.seed,
        "resolution": [prepared.camera.width, prepared.camera.height],
        "camera_jitter": config.camera_jitter, "visibility": config.visibility,
        "densities": prepared.densities}))


def content_digest(passes: int, leaves) -> str:
    """SHA-256 of the pass count and the arrays (dtypes, shapes, bytes)."""
    digest = hashlib.sha256(f"{passes}".encode())
    for a in leaves:
        digest.update(f"{a.dtype}{a.shape}".encode())
        digest.update(np.ascontiguousarray(a).data)
    return digest.hexdigest()


def write_checkpoint(path, key: dict, snapshot, layout: Layout, order) -> None:
    passes, acc, hist = snapshot
    with interrupt.saving():  # the watchdog lets it finish (waiting for queued passes too)
        leaves = layout.image_of(acc, order) + [np.asarray(h) for h in hist]
        stamp = {"version": CHECKPOINT_VERSION, "passes": passes,
                 "digest": content_digest(passes, leaves)}
        marker = np.frombuffer(json.dumps(stamp).encode(), np.uint8)
        path = Path(path)
        with io.atomic_paths(path, path.with_name(path.name + ".json"),
                             checkpoint=True) as (npz, meta):
            with open(npz, "wb") as file:
                np.savez(io.Stream(file), *leaves, **{MARKER: marker})
            meta.write_text(io.json_text({**stamp, **key}), encoding="utf-8")


def read_checkpoint(path, key: dict, layout: Layout, hist):
    """`(passes, (image-wide leaves, histograms))` of the checkpoint at `path`; raises unless
    it is a whole jaxmis checkpoint (both halves from the same write, unedited) written by a
    render with the same `key` (and holds arrays like `layout`'s and `hist`)."""
    path = Path(path)
    sidecar = path.with_name(path.name + ".json")
    not_ours = ValueError(f"resume: {path} is not a jaxmis checkpoint (version "
                          f"{CHECKPOINT_VERSION})")
    try:
        with open(path, "rb") as file:
            if file.read(4) != b"PK\x03\x04":  # not a zip archive, as every npz is
                raise not_ours
            file.seek(0)
            with np.load(file, allow_pickle=False) as npz:
                if MARKER not in npz.files:
                    raise not_ours
                stamp = json.loads(npz[MARKER].tobytes())
                leaves = [npz[f"arr_{i}"] for i in range(len(npz.files) - 1)]
        meta = json.loads(sidecar.read_text(encoding="utf-8"))
        if not isinstance(stamp, dict) or not isinstance(meta, dict):
            raise TypeError("not a JSON object")
    except (OSError, KeyError, TypeError, UnicodeDecodeError, zipfile.BadZipFile,
            ValueError) as error:
        if error is not_ours:
            raise
        raise ValueError(f"resume: {path} is not a readable jaxmis checkpoint: {error}"
                         ) from None
    if stamp.get("version") != CHECKPOINT_VERSION or meta.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"resume: {path} is not a checkpoint of this version "
                         f"({CHECKPOINT_VERSION})")
    passes = stamp.get("passes")
    if meta.get("passes") != passes or meta.get("digest") != stamp.get("digest"):
        raise ValueError(f"resume: {path} and {sidecar.name} are not from the same checkpoint "
                         f"({meta.get('passes')!r} passes in {sidecar.name}, {passes!r} in "
                         f"{path.name}; interrupted between their renames, or edited)")
    if (isinstance(passes, bool) or not isinstance(passes, int) or passes < 0
            or content_digest(passes, leaves) != stamp.get("digest")):
        raise ValueError(f"resume: {path} has been altered (its pass count or arrays do not "
                         "match its digest)")
    differ = [k for k in key if meta.get(k) != key[k]]
    if differ:
        raise ValueError(f"resume: {path} was written by a different render ({', '.join(differ)}"
                         " differ)")
    like = layout.image + list(hist)
    if len(leaves) != len(like) or any(a.shape != b.shape or a.dtype != b.dtype
                                       for a, b in zip(leaves, like)):
        raise ValueError(f"resume: {path} holds arrays unlike this render's")
    split = len(leaves) - len(hist)
    return passes, (leaves[:split], tuple(jnp.asarray(h) for h in leaves[split:]))
