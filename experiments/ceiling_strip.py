"""The Cornell ceiling strip (issues 23, 25): jaxmis's path tracer against Mitsuba 3 per depth
on a small film that sees only the ceiling's front edge.

    python experiments/ceiling_strip.py [FILE] [--depths 3,4,5,6] [--spp 1024] [--rounds 4]
        [--ref-spp 4096] [--ref-chunks 4] [--continuation bsdf] [--intersect auto]
        [--seed 0] [--variant NAME] [--out results/ceiling_strip] [--rescore]

FILE (default mitsuba-data's `scenes/cbox/cbox-rgb.xml`) is copied with its sensor replaced by
a camera under the ceiling looking straight up (film 96 x 32, box filter): rows are the
ceiling's depth z (2 units a row, z 0-64 from the open front), columns its x (182-374, the
middle of the strip). Both renderers render that copy at every max_depth d of `--depths`
(Mitsuba: `path` with the file's BSDFs and light, chunk c seeded 10000 + seed + c at every
depth, so that d and d - 1 share their random numbers and their difference, depth d - 2's
contribution, has little variance; jaxmis: power, bsdf + area, `--layers`, its `depth<v>`
contributions, round r seeded seed + r).
Prints per depth and per band of rows the relative difference jaxmis - Mitsuba (± se pooled
over the band's pixels) and the ratio of the two renderers' per-sample variances. Writes
`<out>/result.json` and `<out>/renders.npz` atomically; `--rescore` recomputes the numbers
from the saved renders.
"""

from __future__ import annotations

import argparse
import contextlib
import io as stdio
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

from jaxmis import io
from jaxmis.mitsuba import load_scene
from jaxmis.render.render import RenderConfig, render

sys.path.insert(0, str(Path(__file__).resolve().parent))
from validate_mitsuba import pick_variant  # noqa: E402

WIDTH, HEIGHT = 96, 32
CEILING_Y, Z_MID, DISTANCE = 548.8, 32.0, 100.0
#: row bands (z ranges of 2 units a row): the published strip's z 10-24 and the rest
BANDS = {"z 0-10": (0, 5), "z 10-24": (5, 12), "z 24-40": (12, 20), "z 40-64": (20, 32)}

SENSOR = f"""<sensor type="perspective">
        <string name="fov_axis" value="smaller"/>
        <float name="fov" value="{np.degrees(2 * np.arctan(HEIGHT / 2 * 2 / DISTANCE)):.6f}"/>
        <transform name="to_world">
            <lookat origin="278, {CEILING_Y - DISTANCE}, {Z_MID}"
                    target="278, {CEILING_Y}, {Z_MID}" up="0, 0, 1"/>
        </transform>
        <sampler type="independent"><integer name="sample_count" value="16"/></sampler>
        <film type="hdrfilm">
            <integer name="width" value="{WIDTH}"/>
            <integer name="height" value="{HEIGHT}"/>
            <rfilter type="box"/>
            <string name="pixel_format" value="rgb"/>
        </film>
    </sensor>"""


def strip_scene(source: Path, max_depth: int, target: Path, edit=None) -> Path:
    """`source` with the strip camera, `max_depth` and absolute mesh paths, at `target`;
    `edit(text) -> text` modifies it further (an experiment's variant of the scene)."""
    text = source.read_text()
    text = re.sub(r"<sensor.*?</sensor>", SENSOR, text, count=1, flags=re.S)
    text = re.sub(r'(<integer name="max_depth" value=")[^"]*"', rf'\g<1>{max_depth}"', text)
    text = text.replace('value="meshes/', f'value="{source.parent}/meshes/')
    if edit is not None:
        text = edit(text)
    target.write_text(text)
    return target


def mitsuba_depths(mi, files: dict, spp: int, chunks: int, seed: int) -> dict:
    """`{d: [chunks, H, W, 3]}`, chunk c seeded alike (10000 + seed + c) at every depth."""
    out = {}
    for d, path in files.items():
        with contextlib.redirect_stdout(stdio.StringIO()):
            scene = mi.load_file(str(path))
        out[d] = np.stack([np.array(mi.render(scene, spp=spp, seed=10_000 + seed + c),
                                    np.float64)[..., :3] for c in range(chunks)])
    return out


def jaxmis_layers(path: Path, spp: int, rounds: int, continuation: str,
                  intersect: str, seed: int) -> dict:
    """`{name: [rounds, H, W, 3]}`: the image and its `emission`, `depth<v>` layers; round
    r seeded `seed + r`."""
    scene = load_scene(path)
    out: dict[str, list] = {}
    for r in range(rounds):
        res = render(scene, RenderConfig(spp=spp, seed=seed + r, strategy="power",
                                         techniques=("bsdf", "area"), layers=True,
                                         continuation=continuation, intersect=intersect),
                     progress=False)
        out.setdefault("image", []).append(np.asarray(res.image, np.float64))
        for k, v in res.layers.items():
            if k == "emission" or re.fullmatch(r"depth\d+", k):
                out.setdefault(k, []).append(np.asarray(v, np.float64))
    return {k: np.stack(v) for k, v in out.items()}


def rel(jx: np.ndarray, ref: np.ndarray, rows: tuple[int, int]) -> tuple[float, float]:
    """Relative difference of the band's means (all channels) and its se, pooled over the
    band's pixels (each pixel's variance from the spread of its rounds or chunks: many more
    degrees of freedom than the spread of 4 band means, which can be far off by chance)."""
    a, b = (x[:, rows[0]:rows[1]].mean(-1) for x in (jx, ref))
    var = sum((x.var(0, ddof=1) / len(x)).sum() for x in (a, b)) / a[0].size**2
    return float(a.mean() / b.mean() - 1), float(np.sqrt(var) / abs(b.mean()))


def compare_depths(jx: dict, ref: dict, depths: list[int]) -> list[dict]:
    """Per max_depth d: the image, and depth d - 2's contribution (Mitsuba: d minus d - 1
    of the same chunks; jaxmis: its layer), per band."""
    rows = []
    for d in depths:
        for what, a, b in (("image", jx[d]["image"], ref[d]),
                           (f"depth{d - 2}", jx[d].get(f"depth{d - 2}"),
                            ref[d] - ref[d - 1] if d - 1 in ref else None)):
            if a is None or b is None:
                continue
            entry = {"max_depth": d, "what": what}
            for name, band in BANDS.items():
                entry[name] = rel(a, b, band)
            rows.append(entry)
            print(f"md {d} {what:7s} " + "  ".join(
                f"{k}: {100 * v[0]:+6.2f}% ± {100 * v[1]:.2f}" for k, v in entry.items()
                if k in BANDS), flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("file", nargs="?", type=Path,
                    default=Path("/tmp/mitsuba-data/scenes/cbox/cbox-rgb.xml"))
    ap.add_argument("--depths", default="3,4,5,6")
    ap.add_argument("--spp", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--ref-spp", type=int, default=4096)
    ap.add_argument("--ref-chunks", type=int, default=4)
    ap.add_argument("--continuation", default="bsdf", choices=["bsdf", "fresh"])
    ap.add_argument("--intersect", default="auto", choices=["auto", "kernel", "embree"])
    ap.add_argument("--seed", type=int, default=0,
                    help="jaxmis round r: seed + r; Mitsuba chunk c: 10000 + seed + c")
    ap.add_argument("--variant", default="auto")
    ap.add_argument("--out", type=Path, default=Path("results/ceiling_strip"))
    ap.add_argument("--rescore", action="store_true",
                    help="no rendering: the numbers from <out>/renders.npz")
    args = ap.parse_args(argv)
    depths = [int(x) for x in args.depths.split(",")]
    if args.rescore:
        with np.load(args.out / "renders.npz") as saved:
            ref = {d: saved[f"mitsuba_{d}"] for d in range(1, 64) if f"mitsuba_{d}" in saved}
            jx = {d: {k.split("_", 2)[2]: saved[k] for k in saved.files
                      if k.startswith(f"jaxmis_{d}_")} for d in depths}
        variant = "(saved)"
    else:
        variant, why = pick_variant(args.variant)
        import mitsuba as mi

        mi.set_variant(variant)
        print(f"Mitsuba {mi.__version__} {variant} ({why})", flush=True)
        with tempfile.TemporaryDirectory() as tmp:
            need = sorted(set(depths) | {d - 1 for d in depths})
            files = {d: strip_scene(args.file, d, Path(tmp) / f"strip-{d}.xml") for d in need}
            ref = mitsuba_depths(mi, files, args.ref_spp, args.ref_chunks, args.seed)
            jx = {d: jaxmis_layers(files[d], args.spp, args.rounds, args.continuation,
                                   args.intersect, args.seed) for d in depths}
    rows = compare_depths(jx, ref, depths)
    for d in depths:  # per-sample variances: the same estimator should give the same
        ratio = (jx[d]["image"].var(0, ddof=1).mean() * args.spp
                 / (ref[d].var(0, ddof=1).mean() * args.ref_spp))
        print(f"md {d}: per-sample variance jaxmis / Mitsuba {ratio:.3f}")
        rows.append({"max_depth": d, "what": "variance_ratio", "value": float(ratio)})
    meta = io.run_metadata(seed=args.seed, config={k: str(v) for k, v in vars(args).items()}
                           | {"variant": variant})
    io.write_json(args.out / "result.json", {**meta, "bands": BANDS, "rows": rows})
    if not args.rescore:
        with io.atomic_path(args.out / "renders.npz") as tmp_file:
            np.savez_compressed(tmp_file, **{f"mitsuba_{d}": v for d, v in ref.items()},
                                **{f"jaxmis_{d}_{k}": v for d, j in jx.items()
                                   for k, v in j.items()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
