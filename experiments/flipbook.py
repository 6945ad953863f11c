"""One self-contained HTML page comparing images of the same view, after SeeSharp's flip-book.

`write_flipbook` puts the reference, each method's image, its error maps and its layers into
one file: base64 PNG data URIs, inline CSS and JavaScript (`flipbook.js`), and a
Content-Security-Policy that forbids every network request. The page flips between the images
(keys 1–9, ← →, tabs), cycles image → relative squared error → signed relative error → layers
(key e), changes the exposure (+ − 0) of the linear image decoded in the browser, zooms (wheel)
and pans (drag) the current view and the reference together, and shows predefined crops of
every method magnified. With `#selftest` in the URL it tests itself (`check_html.py`).

Images travel as RGBE PNGs (8-bit mantissas and a shared exponent, about 0.4% of the brightest
channel), so the exposure applies to linear values. Error maps and layers are palette PNGs of a
matplotlib colormap, each mode on one colour scale shared by all methods, with a legend: the
relative squared error on a log scale, signed maps diverging about 0.

Usage: python experiments/flipbook.py --demo out.html
"""

import argparse
import base64
import dataclasses
import html
import json
from io import BytesIO
from pathlib import Path

import imageio.v3 as iio
import matplotlib
import numpy as np
import PIL.Image

from jaxmis import io
from jaxmis.render.output import tonemap_srgb

RELMSE_EPS = 1e-2  # as render_report.py: relMSE = mean((x - ref)^2 / (ref^2 + eps))
SCALE_PERCENTILES = (1.0, 99.0)  # of all methods' values: the ends of a log scale, the upper
# one of a linear scale (of |values| for a diverging one); beyond: clipped
COLORMAPS = {"log": "inferno", "linear": "viridis", "diverging": "RdBu_r"}  # by kind of scale
COLOR_LEVELS = 255  # colours of a map, below index 255: BAD_COLOR
BAD_COLOR = (255, 0, 255)  # non-finite values in error maps and layers
SCRIPT = Path(__file__).with_name("flipbook.js")
STYLE = """
body{font:14px system-ui,sans-serif;margin:16px;background:#222;color:#ddd}
button{font:inherit;background:#333;color:#ddd;border:1px solid #555;border-radius:3px;
 padding:3px 8px;margin:0 4px 4px 0;cursor:pointer;vertical-align:top}
button.active{background:#ddd;color:#111}
.tab small{display:block;opacity:.75}
#views{display:flex;gap:12px;flex-wrap:wrap;margin:8px 0}
figure{margin:0}
.viewport{position:relative;overflow:hidden;background:#111;cursor:grab;user-select:none}
.stage{position:absolute;left:0;top:0;transform-origin:0 0}
canvas{image-rendering:pixelated;display:block}
.outline{position:absolute;border:1px solid;pointer-events:none}
.missing{position:absolute;inset:0;display:flex;align-items:center;justify-content:center}
.missing[hidden],#legend[hidden]{display:none}
#legend img{width:256px;height:12px;vertical-align:middle;margin:0 6px}
#readout{font-family:monospace;margin-left:12px}
.crops td,.crops th{padding:2px 4px;font-size:12px;font-weight:normal;text-align:center}
.crops canvas{border:2px solid transparent;cursor:pointer}
.crops td.current canvas{border-color:#ddd}
.crops td.absent canvas{visibility:hidden}
.help{opacity:.7}
"""
CSP = ("default-src 'none'; img-src data:; style-src 'unsafe-inline'; "
       "script-src 'unsafe-inline'")


@dataclasses.dataclass(frozen=True)
class FlipbookMaps:
    """What a page shows besides the images, as numbers.

    `maps[mode][entry]` is the `[H, W]` map of an entry ("reference", then the methods) in a
    mode: `"relse"`, `"signed"` or `"layer:<name>"` (entries without that layer are absent);
    `scales[mode]` is `(lo, hi)`, the ends of the mode's colour scale, and `kinds[mode]` its
    kind: `"log"`, `"linear"` or `"diverging"` (linear, centred on 0), a key of `COLORMAPS`.
    """

    maps: dict[str, dict[str, np.ndarray]]
    scales: dict[str, tuple[float, float]]
    kinds: dict[str, str]


def relative_squared_error(image: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per pixel, the mean over RGB of $(x - r)^2 / (r^2 + ε)$: relMSE is its mean."""
    return np.mean((image - reference) ** 2 / (reference**2 + RELMSE_EPS), axis=-1)


def signed_relative_error(image: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per pixel, the mean over RGB of $(x - r) / \\sqrt{r^2 + ε}$, whose square per channel
    is the relative squared error."""
    return np.mean((image - reference) / np.sqrt(reference**2 + RELMSE_EPS), axis=-1)


def encode_rgbe(image: np.ndarray) -> np.ndarray:
    """`[H, W, 3]` linear RGB as `[2H, W, 3]` bytes: mantissas above, each pixel's exponent
    (+128 in all three channels; 0 for black) below. Negative and NaN values become 0."""
    x = np.clip(np.nan_to_num(image, nan=0.0), 0.0, 1e30)
    brightest = x.max(axis=-1, keepdims=True)
    _, exponent = np.frexp(brightest)  # brightest < 2^exponent
    stored = np.where(brightest > 0, exponent + 128, 0)
    black = stored < 1
    mantissa = np.where(black, 0, np.floor(x * 2.0 ** (8 - exponent)))
    stored = np.where(black, 0, stored).repeat(3, axis=-1)
    return np.concatenate([mantissa, stored]).astype(np.uint8)


def decode_rgbe(rgbe: np.ndarray) -> np.ndarray:
    """The linear image that `encode_rgbe` stored (as `flipbook.js` decodes it)."""
    mantissa, stored = np.split(rgbe.astype(np.float64), 2)
    return np.where(stored > 0, (mantissa + 0.5) * 2.0 ** (stored - 136), 0.0)


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _png_uri(pixels: np.ndarray) -> str:
    return _data_uri(iio.imwrite("<bytes>", pixels, extension=".png"))


def _palette(cmap: str) -> np.ndarray:
    """`[COLOR_LEVELS, 3]` 8-bit colours of a matplotlib colormap, low to high."""
    colors = matplotlib.colormaps[cmap].resampled(COLOR_LEVELS)(np.arange(COLOR_LEVELS))
    return np.round(colors[:, :3] * 255).astype(np.uint8)


def _scale_position(values: np.ndarray, kind: str, lo: float, hi: float) -> np.ndarray:
    """Where `values` lie on a colour scale from `lo` (0) to `hi` (1), not clipped."""
    if kind == "log":
        return np.log10(np.maximum(values, lo) / lo) / np.log10(hi / lo)
    return (values - lo) / (hi - lo)


def _colormapped_uri(values: np.ndarray, kind: str, lo: float, hi: float) -> str:
    """A palette PNG (one byte a pixel): `COLOR_LEVELS` colours from lo to hi (clipped), then
    `BAD_COLOR` for non-finite values."""
    t = _scale_position(values, kind, lo, hi)
    index = np.where(np.isfinite(t), np.clip(np.floor(t * COLOR_LEVELS), 0, COLOR_LEVELS - 1),
                     COLOR_LEVELS)
    image = PIL.Image.fromarray(index.astype(np.uint8))
    colors = np.concatenate([_palette(COLORMAPS[kind]), [BAD_COLOR]]).astype(np.uint8)
    image.putpalette(colors.tobytes())
    buffer = BytesIO()
    image.save(buffer, format="png")
    return _data_uri(buffer.getvalue())


def _scale(maps: list[np.ndarray], kind: str) -> tuple[float, float]:
    """The ends of a colour scale from the finite values of `maps` (`SCALE_PERCENTILES`)."""
    values = np.concatenate([m[np.isfinite(m)].ravel() for m in maps] + [np.zeros(0)])
    if kind == "log":
        positive = values[values > 0]
        if not positive.size:
            return 0.1, 1.0
        lo, hi = map(float, np.percentile(positive, SCALE_PERCENTILES))
        return (lo, hi) if lo < hi else (hi / 10, hi)
    top = float(np.percentile(np.abs(values), SCALE_PERCENTILES[1])) if values.size else 0.0
    top = top if top > 0 else 1.0
    return (-top, top) if kind == "diverging" else (0.0, top)


def _check_inputs(reference, methods, crops) -> None:
    if reference.ndim != 3 or reference.shape[-1] != 3:
        raise ValueError(f"reference: expected [H, W, 3], got {list(reference.shape)}")
    height, width = reference.shape[:2]
    if "reference" in methods:
        raise ValueError("'reference' names the reference; rename that method")
    for name, method in methods.items():
        if np.shape(method["image"]) != reference.shape:
            raise ValueError(f"{name}: image {list(np.shape(method['image']))}, "
                             f"reference {list(reference.shape)}")
        for layer, values in method.get("layers", {}).items():
            shape = np.shape(values)
            if shape[:2] != (height, width) or len(shape) not in (2, 3) or shape[2:] not in (
                    (), (3,)):
                raise ValueError(f"{name}: layer {layer} is {list(shape)}, expected "
                                 f"[{height}, {width}] or [{height}, {width}, 3]")
    for x, y, w, h in crops:
        if not (0 <= x and 0 <= y and w > 0 and h > 0 and x + w <= width and y + h <= height):
            raise ValueError(f"crop {(x, y, w, h)} (x, y, width, height) is not inside the "
                             f"{width}×{height} image")


def write_flipbook(
    path,
    title: str,
    reference: np.ndarray,
    methods: dict[str, dict],
    *,
    exposure: float = 0.0,
    crops=(),
    notes_html: str = "",
) -> FlipbookMaps:
    """Write a flip-book page comparing `methods` with `reference` to `path` (atomically).

    **Arguments:**
    - `path`: the `.html` file.
    - `title`: the page's title (text).
    - `reference`: the linear HDR reference, `[H, W, 3]`.
    - `methods`: name → `{"image": [H, W, 3] linear, "layers": {name: [H, W] or [H, W, 3]}
      (optional; 3 channels are shown as their mean), "caption": str (optional)}`, in the
      order of the tabs (keys 2–9; key 1 is the reference).
    - `exposure`: the initial exposure in stops.
    - `crops`: `(x, y, width, height)` rectangles in pixels, shown magnified for every method.
    - `notes_html`: HTML shown under the title.

    **Returns:** the `FlipbookMaps` the page shows.
    """
    reference = np.asarray(reference, np.float64)
    _check_inputs(reference, methods, crops)
    images = {"reference": reference} | {
        name: np.asarray(method["image"], np.float64) for name, method in methods.items()}
    shown, modes = _maps_and_modes(reference, images, methods)
    height, width = reference.shape[:2]
    probe_pixels = [(width // 4, height // 4), (width // 2, height // 2),
                    (3 * width // 4, 3 * height // 4), (width - 1, 0)]
    entries, probes = [], []
    for index, (name, image) in enumerate(images.items()):
        rgbe = encode_rgbe(image)
        decoded = decode_rgbe(rgbe)
        for x, y in probe_pixels:  # the self-test compares the canvas with these
            probes.append({"entry": index, "x": x, "y": y, **{
                field: tonemap_srgb(decoded[y, x] * 2.0 ** (exposure + stops)).tolist()
                for field, stops in (("srgb", 0), ("srgb_plus1", 1))}})
        relmse = float(shown.maps["relse"][name].mean())
        entries.append({
            "name": name, "caption": methods.get(name, {}).get("caption", ""),
            "relmse": relmse if np.isfinite(relmse) else None, "rgbe": _png_uri(rgbe),
            "maps": {key: _colormapped_uri(by_entry[name], shown.kinds[key], *shown.scales[key])
                     for key, by_entry in shown.maps.items() if name in by_entry}})
    data = {"width": width, "height": height, "exposure": exposure, "entries": entries,
            "modes": modes, "crops": [list(map(int, c)) for c in crops], "probes": probes}
    io.write_text(path, "\n".join([
        "<!doctype html>", "<html lang=en><meta charset=utf-8>",
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">',
        f"<title>{html.escape(title)}</title>", f"<style>{STYLE}</style>",
        f"<h1>{html.escape(title)}</h1>", notes_html, "<div id=flipbook></div>",
        # "</" would end the script element early; "<\/" is the same JSON string
        "<script type=application/json id=flipbook-data>"
        + json.dumps(data, allow_nan=False).replace("</", "<\\/") + "</script>",
        f"<script>\n{SCRIPT.read_text()}</script>", ""]))
    return shown


def _maps_and_modes(reference, images, methods) -> tuple[FlipbookMaps, list[dict]]:
    """The maps of every entry and the page's modes (label, legend, scale), image first."""
    maps = {"relse": {n: relative_squared_error(x, reference) for n, x in images.items()},
            "signed": {n: signed_relative_error(x, reference) for n, x in images.items()}}
    kinds = {"relse": "log", "signed": "diverging"}
    modes = [{"key": "image", "label": "image"},
             {"key": "relse", "label": "rel. squared error",
              "description": f"relative squared error (x − ref)² / (ref² + {RELMSE_EPS}), mean "
                             "over RGB"},
             {"key": "signed", "label": "signed rel. error",
              "description": f"signed relative error (x − ref) / √(ref² + {RELMSE_EPS}), mean "
                             "over RGB (red: too bright)"}]
    for layer in dict.fromkeys(n for m in methods.values() for n in m.get("layers", {})):
        key = f"layer:{layer}"
        values = {name: np.asarray(m["layers"][layer], np.float64) for name, m in
                  methods.items() if layer in m.get("layers", {})}
        maps[key] = {name: v.mean(-1) if v.ndim == 3 else v for name, v in values.items()}
        signed = any(np.nanmin(v, initial=0.0) < 0 for v in maps[key].values())
        kinds[key] = "diverging" if signed else "linear"
        rgb = any(v.ndim == 3 for v in values.values())
        modes.append({"key": key, "label": layer,
                      "description": f"layer {layer}" + (", mean over RGB" if rgb else "")})
    scales = {}
    low, high = SCALE_PERCENTILES
    for mode in modes[1:]:
        key = mode["key"]
        scales[key] = _scale([v for name, v in maps[key].items() if name != "reference"],
                             kinds[key])
        mode["lo"], mode["hi"] = scales[key]
        mode["legend"] = _png_uri(_palette(COLORMAPS[kinds[key]])[None])
        mode["description"] += (f"; log scale from percentile {low:g} to {high:g} of the methods"
                                if kinds[key] == "log" else
                                f"; ends at percentile {high:g} of the methods")
    return FlipbookMaps(maps, scales, kinds), modes


def demo_images(size: int = 256, seed: int = 0) -> tuple[np.ndarray, dict]:
    """A smooth HDR reference and three Monte Carlo-like estimates of it (mean of n samples
    with exponential noise), one biased, one with a signed α-like layer."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size] / size
    glow = 2.0 * np.exp(-((x - 0.35) ** 2 + (y - 0.4) ** 2) / 0.02)
    shade = 0.3 + 0.2 * np.sin(6 * x) * np.cos(4 * y)
    reference = np.stack([shade + glow, 0.8 * shade + 0.6 * glow, 0.6 * shade + 0.2 * glow], -1)

    def estimate(samples, bias=1.0):
        return bias * reference * rng.gamma(samples, 1 / samples, reference.shape)

    return reference, {
        "1 spp": {"image": estimate(1), "caption": "1 sample"},
        "16 spp": {"image": estimate(16), "caption": "16 samples",
                   "layers": {"alpha bsdf": np.sin(8 * x) * (1 - y) - 0.2}},
        "16 spp biased": {"image": estimate(16, bias=0.9), "caption": "16 samples, 10% dark"},
    }


def write_demo(path) -> FlipbookMaps:
    """The demo page (`demo_images`, two crops) at `path`."""
    reference, methods = demo_images()
    return write_flipbook(path, "jaxmis flip-book demo", reference, methods,
                          crops=[(40, 170, 40, 40), (160, 150, 48, 32)],
                          notes_html="<p>Synthetic images: no renders needed.</p>")


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--demo", type=Path, required=True, help="write the demo page here")
    args = parser.parse_args()
    write_demo(args.demo)
    print(f"wrote {args.demo}; check it with: python experiments/check_html.py {args.demo}")


if __name__ == "__main__":
    main()
