"""Gaussian-filter tail blocks: bias or rare events? (issue 23)

    python experiments/filter_tail.py [FILE] [--spp 256] [--rounds 16] [--low-rounds 1]
        [--ref-spp 1024] [--ref-chunks 4] [--out results/filter_tail]

FILE (default `/tmp/mitsuba-data/scenes/cbox/cbox.xml`, Mitsuba's gaussian filter) is
rendered with `direct` illumination by jaxmis (power, bsdf + area: the camera sample drawn
from the filter) in `--rounds` rounds of `--spp` (seeds 0, 1, ...) and by Mitsuba 3 `direct`
(filter weights splatted) in `--ref-chunks` chunks of `--ref-spp`. The 8x8-block test
(`published_scenes.compare`) is run on the first `--low-rounds` rounds against the reference
and on all of them. Blocks that are *silent* at the low count (jaxmis's rounds all agree:
no sample reached any light) are followed to the high count: if the tail is bias, they stay
beyond 4 sigma (or silent) with their own variance; if rare events, samples reach them and
their z falls to the normal range. Writes `<out>/result.json` and the renders
(`jaxmis.npz`, `mitsuba.npz`) atomically.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from jaxmis import io
from jaxmis.mitsuba import load_scene
from jaxmis.render.render import RenderConfig, render

sys.path.insert(0, str(Path(__file__).resolve().parent))
from published_scenes import BLOCK, blocks, compare, sample_bound  # noqa: E402
from validate_mitsuba import pick_variant  # noqa: E402


def block_z(jx: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per block and channel: z with jaxmis's own variance, and whether it is zero."""
    vj = blocks(jx.var(0, ddof=1) / len(jx)).sum((1, 3)) / BLOCK**4
    vr = blocks(ref.var(0, ddof=1) / len(ref)).sum((1, 3)) / BLOCK**4
    d = blocks(jx.mean(0)).mean((1, 3)) - blocks(ref.mean(0)).mean((1, 3))
    sigma = np.sqrt(vj + vr)
    return np.abs(d) / np.where(sigma > 0, sigma, np.inf), vj == 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("file", nargs="?", type=Path,
                    default=Path("/tmp/mitsuba-data/scenes/cbox/cbox.xml"))
    ap.add_argument("--spp", type=int, default=256)
    ap.add_argument("--rounds", type=int, default=16)
    ap.add_argument("--low-rounds", type=int, default=2)
    ap.add_argument("--ref-spp", type=int, default=1024)
    ap.add_argument("--ref-chunks", type=int, default=4)
    ap.add_argument("--out", type=Path, default=Path("results/filter_tail"))
    args = ap.parse_args(argv)
    if not 2 <= args.low_rounds < args.rounds:
        ap.error("need 2 <= --low-rounds < --rounds")
    variant, why = pick_variant("auto")
    import mitsuba as mi

    mi.set_variant(variant)
    ms = mi.load_file(str(args.file))
    direct = mi.load_dict({"type": "direct"})
    ref = np.stack([np.array(mi.render(ms, integrator=direct, spp=args.ref_spp,
                                       seed=10_000 + c), np.float64)[..., :3]
                    for c in tqdm(range(args.ref_chunks), desc="Mitsuba direct")])
    scene = load_scene(args.file)
    config = dict(strategy="power", techniques=("bsdf", "area"), integrator="direct")
    jx = np.stack([np.asarray(render(scene, RenderConfig(spp=args.spp, seed=r, **config),
                                     progress=False).image, np.float64)
                   for r in tqdm(range(args.rounds), desc="jaxmis")])
    with io.atomic_path(args.out / "jaxmis.npz") as tmp_file:
        np.savez_compressed(tmp_file, rounds=jx.astype(np.float32), spp=args.spp)
    with io.atomic_path(args.out / "mitsuba.npz") as tmp_file:
        np.savez_compressed(tmp_file, chunks=ref.astype(np.float32), spp=args.ref_spp)
    low, high = jx[:args.low_rounds], jx
    bound = sample_bound(scene)
    summary = {}
    for name, part in (("low", low), ("high", high)):
        summary[name] = compare(part, ref, len(part) * args.spp, bound) | {
            "spp": len(part) * args.spp}
    z_low, silent_low = block_z(low, ref)
    z_high, silent_high = block_z(high, ref)
    followed = np.argwhere(silent_low & (blocks(ref.mean(0)).mean((1, 3)) > 0))
    summary["silent_at_low"] = {
        "count": int(len(followed)),
        "still_silent_at_high": int(sum(silent_high[tuple(t)] for t in followed)),
        "beyond_4_sigma_at_high_own_variance": int(sum(
            z_high[tuple(t)] > 4 for t in followed if not silent_high[tuple(t)])),
        "max_z_at_high_own_variance": float(max(
            [z_high[tuple(t)] for t in followed if not silent_high[tuple(t)]] or [0.0])),
        "blocks": [{"row": i, "col": j, "channel": c,
                    "reference": float(blocks(ref.mean(0)).mean((1, 3))[i, j, c]),
                    "jaxmis_high": float(blocks(high.mean(0)).mean((1, 3))[i, j, c]),
                    "z_high": float(z_high[i, j, c]), "silent_high": bool(silent_high[i, j, c])}
                   for i, j, c in followed.tolist()[:40]],
    }
    meta = io.run_metadata(seed=0, config={**{k: str(v) for k, v in vars(args).items()},
                                           "variant": variant, "variant_why": why, **config})
    io.write_json(args.out / "result.json", {**meta, "result": summary})
    for name in ("low", "high"):
        b, m = summary[name]["blocks"], summary[name]["mean"]
        print(f"{name} ({summary[name]['spp']} spp): mean {100 * m['rel_diff']:+.3f} % ± "
              f"{100 * m['rel_se']:.3f}; beyond 4 sigma {b['beyond_4_sigma']}/{b['count']} "
              f"(max z {b['max_z']:.1f}); silent {b['silent']} (beyond {b['silent_beyond']})")
    print(io.json_text({k: v for k, v in summary["silent_at_low"].items() if k != "blocks"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
