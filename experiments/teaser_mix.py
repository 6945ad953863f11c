"""Where in the image the teaser's power / optimal relMSE ratio goes: the ratio over the points
of `teaser_optimum.py` against the ratio image-wide, from the renders of one pair.

From `teaser_study.py`'s equal-spp renders of a power and an optimal method (every seed),
per-pixel relMSE maps (mean over the seeds and channels, over the pixels that see no light
directly, against the study's reference, its own per-pixel relMSE subtracted, as
`teaser_report.py`). Reported: the ratio of the
pooled relMSE image-wide; over the pixels of `--optimum`'s points (the centres at which the
exact optimum was computed); over `--draws` random draws of as many shaded pixels (how far
a sample of that size strays from the image); and over the shares of pixels with the
largest power error against the rest (where the two strategies' errors concentrate).

Writes `<results>/mix-<optimal method>.json`.
Usage: python experiments/teaser_mix.py RESULTS POWER OPTIMAL [--optimum optimum.json]
"""

import argparse
import json
from pathlib import Path

import numpy as np
from paper_report import EPS, image_of
from teaser_report import TeaserReference

from jaxmis import io as jio

SHARES = (0.01, 0.05, 0.1, 0.25, 0.5)


def relmse_map(folder: Path, ref: TeaserReference, own: np.ndarray) -> np.ndarray:
    """Per-pixel relMSE over the seeds, less the reference's own (`own`, per pixel)."""
    images = [image_of(f)[0] for f in sorted(folder.glob("seed*.exr"))]
    if not images:
        raise SystemExit(f"{folder}: no seed*.exr renders")
    return np.mean([((im - ref.image) ** 2 / (ref.image**2 + EPS)).mean(-1) for im in images],
                   0) - own


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", type=Path)
    parser.add_argument("power")
    parser.add_argument("optimal")
    parser.add_argument("--optimum", type=Path, required=True,
                        help="teaser_optimum.py's optimum.json (its points' pixels)")
    parser.add_argument("--draws", type=int, default=2000)
    args = parser.parse_args()
    study = json.loads((args.results / "study.json").read_text())
    ref = TeaserReference(args.results / "reference", study["scene"])
    chunks = np.stack([np.load(f) for f in sorted((args.results / "reference").glob(
        "chunk*.npy"))])
    own = (chunks.var(0, ddof=1) / len(chunks) / (ref.image**2 + EPS)).mean(-1)
    power, optimal = (relmse_map(args.results / "equal-spp" / m, ref, own)
                      for m in (args.power, args.optimal))
    shaded = ref.shaded.ravel()
    p, o = power.ravel()[shaded], optimal.ravel()[shaded]
    points = np.array([row["pixel"] for row in json.loads(args.optimum.read_text())["rows"]])
    at_points = power.ravel()[points].sum() / optimal.ravel()[points].sum()
    rng = np.random.default_rng(0)
    draws = [p[s].sum() / o[s].sum() for s in (rng.choice(len(p), len(points))
                                               for _ in range(args.draws))]
    order = np.argsort(-p)
    shares = []
    for share in SHARES:
        top, rest = order[:int(share * len(p))], order[int(share * len(p)):]
        shares.append({"share": share, "power_relmse_share": float(p[top].sum() / p.sum()),
                       "optimal_relmse_share": float(o[top].sum() / o.sum()),
                       "ratio_top": float(p[top].sum() / o[top].sum()),
                       "ratio_rest": float(p[rest].sum() / o[rest].sum())})
    record = {"settings": {k: str(v) for k, v in vars(args).items()},
              "study_settings": study["settings"], "shaded_pixels": int(shaded.sum()),
              "ratio_image": float(p.sum() / o.sum()), "points": len(points),
              "ratio_at_points": float(at_points),
              "ratio_random_points": {"median": float(np.median(draws)),
                                      "p5": float(np.percentile(draws, 5)),
                                      "p95": float(np.percentile(draws, 95))},
              "by_power_error": shares}
    jio.write_json(args.results / f"mix-{args.optimal}.json", record)
    print(json.dumps({k: record[k] for k in ("ratio_image", "ratio_at_points",
                                             "ratio_random_points")}))
    for s in shares:
        print(f"top {s['share']:.0%} of pixels by power's error: {s['power_relmse_share']:.0%} "
              f"of power's relMSE, {s['optimal_relmse_share']:.0%} of optimal's; ratio there "
              f"{s['ratio_top']:.2f}, elsewhere {s['ratio_rest']:.2f}")


if __name__ == "__main__":
    main()
