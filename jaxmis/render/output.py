"""Writing renders: the image by extension (.exr, .npy, .png) plus a JSON sidecar.

Every file is written atomically (`jaxmis.io`). EXR files hold the image as `RGB` and, with
layers, every per-pixel layer as extra channels (`variance.R`, `alpha.bsdf.G`, ...), like the
extra layers of the paper's integrator.
"""

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import OpenEXR

from .. import io
from .render import RenderResult

IMAGE_FORMATS = (".exr", ".npy", ".png")


def check_output_path(path) -> Path:
    """Raise unless `path` has a supported image extension."""
    path = Path(path)
    if path.suffix.lower() not in IMAGE_FORMATS:
        raise ValueError(f"{path}: unsupported image format (expected .exr, .npy or .png)")
    return path


def tonemap_srgb(image: np.ndarray) -> np.ndarray:
    """Clamp to [0, 1] and apply the sRGB transfer curve; 8-bit."""
    x = np.clip(np.nan_to_num(image, nan=0.0), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    return np.round(srgb * 255).astype(np.uint8)


def exr_channels(result: RenderResult, technique_labels) -> dict[str, np.ndarray]:
    """The image and layers as named EXR channels (float32)."""
    channels = {"RGB": np.ascontiguousarray(result.image, np.float32)}
    for name, layer in result.layers.items():
        if layer.ndim == 2:  # [H, W] (e.g. solve status)
            channels[name] = np.ascontiguousarray(layer, np.float32)
        elif layer.ndim == 3 and layer.shape[-1] == 3:  # [H, W, RGB]
            for c, label in enumerate("RGB"):
                channels[f"{name}.{label}"] = np.ascontiguousarray(layer[..., c], np.float32)
        elif layer.ndim == 3:  # [H, W, N] per technique
            for i, tech in enumerate(technique_labels):
                channels[f"{name}.{tech}"] = np.ascontiguousarray(layer[..., i], np.float32)
        else:  # [H, W, N, RGB]
            for i, tech in enumerate(technique_labels):
                for c, label in enumerate("RGB"):
                    channels[f"{name}.{tech}.{label}"] = np.ascontiguousarray(
                        layer[..., i, c], np.float32)
    return channels


def write_render(result: RenderResult, path, metadata: dict | None = None) -> Path:
    """Write `result` to `path` (by extension) and `path + '.json'` with its stats.

    `.npy` and `.png` hold the image only; with layers, they go to `<path>.layers.npz`. The
    files replace their destinations together, once all are written (`io.atomic_paths`).
    """
    path = check_output_path(path)
    suffix = path.suffix.lower()
    paths = [path, path.with_name(path.name + ".json")]
    if result.layers and suffix != ".exr":
        paths.append(path.with_name(path.name + ".layers.npz"))
    text = io.json_text({**result.stats, **(metadata or {})})
    with io.atomic_paths(*paths) as tmps:
        # through io.Stream: a full disk is an OSError with its cause, not a RuntimeError
        with open(tmps[0], "wb") as file:
            if suffix == ".exr":
                header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
                OpenEXR.File(header, exr_channels(result, result.stats["technique_slots"])
                             ).write(io.Stream(file))
            elif suffix == ".npy":  # np.save(name) would append ".npy" to ".NPY"
                np.save(io.Stream(file), result.image.astype(np.float32))
            else:
                iio.imwrite(io.Stream(file), tonemap_srgb(result.image), extension=".png")
        tmps[1].write_text(text, encoding="utf-8")
        if len(tmps) > 2:
            with open(tmps[2], "wb") as file:
                np.savez_compressed(io.Stream(file), **result.layers)
    return path


def read_exr(path) -> dict[str, np.ndarray]:
    """All channels of an EXR file by name (the image is `RGB`)."""
    with OpenEXR.File(str(path)) as file:
        return {name: np.array(ch.pixels) for name, ch in file.channels().items()}
