"""Where each kernel of a pass spends its time, by source line.

Every kernel of one pass (`bench_render.pass_stages`: the stages a render runs, one tile) is
run under JAX's profiler; each HLO instruction's exclusive time (its trace events less those
nested in them on the same thread) is attributed, through the compiled module's stack frames,
to the innermost `jaxmis` source line that made it (`_fusion.py` and `vec.py` skipped:
their helpers are everywhere; `--depth` lines of the call chain). Instructions without a
frame (conditionals, loops, copies) are listed by name. Times are ns per sample; XLA may run
independent instructions on both cores at once, so a kernel's sum can exceed its wall time.

Why this beside `bench_render`'s roofline: XLA's cost analysis counts a loop body once (the
in-kernel primitive loops, the strategy's scan over a call's passes, `_running_count`), so
its FLOPs and bytes per sample understate those kernels, and it says nothing of where the
time goes. Measured on a busy machine, the shares move by tens of percent from run to run:
run it on a quiet one (the load is in the output).

Writes `OUT/profile_<scene>_<film>.{json,md}` (atomically).
Usage: python benchmarks/profile_kernels.py SCENE [--film 256x256] [--kernel shade]
[--depth 1] [--top 20] [--reps 3] [--out results/bench]
"""

import argparse
import collections
import gzip
import json
import re
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_render as B  # noqa: E402
from jaxmis.io import run_metadata, write_json, write_text  # noqa: E402
from jaxmis.render import passes as P  # noqa: E402
from jaxmis.render.prepare import prepare  # noqa: E402

_SKIPPED = ("_fusion.py", "vec.py")


def _section(hlo: str, name: str) -> list[str]:
    match = re.search(rf"^{name}\n(.*?)\n\n", hlo, re.S | re.M)
    return match.group(1).splitlines() if match else []


def source_lines(hlo: str, depth: int) -> dict:
    """`{instruction name: 'file:line function < ...'}` from the module's stack frames."""
    files = {int(s.split()[0]): s.split('"')[1] for s in _section(hlo, "FileNames")}
    funcs = {int(s.split()[0]): s.split('"')[1] for s in _section(hlo, "FunctionNames")}
    fields = lambda s: {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", s)}  # noqa: E731
    locations = {int(s.split()[0]): fields(s) for s in _section(hlo, "FileLocations")}
    frames = {int(s.split()[0]): fields(s) for s in _section(hlo, "StackFrames")}

    def where(frame: int) -> str:
        chain, seen = [], set()
        while frame in frames and frame not in seen:
            seen.add(frame)
            loc = locations[frames[frame]["file_location_id"]]
            path = files[loc["file_name_id"]]
            if "jaxmis" in path and not path.endswith(_SKIPPED):
                chain.append(f"{Path(path).name}:{loc['line']} {funcs[loc['function_name_id']]}")
            frame = frames[frame]["parent_frame_id"]
        return " < ".join(chain[:depth])

    return {m.group(1): where(int(m.group(2))) for m in re.finditer(
        r"^\s*(?:ROOT )?%(\S+) = .*?stack_frame_id=(\d+)", hlo, re.M)}


def exclusive_times(trace_dir: Path, names) -> collections.Counter:
    """Microseconds per event name (among `names`), less the events nested in each."""
    trace = json.load(gzip.open(next(trace_dir.rglob("*.trace.json.gz"))))
    events = sorted((e for e in trace["traceEvents"] if e.get("ph") == "X"
                     and e["name"] in names),
                    key=lambda e: (e["pid"], e["tid"], e["ts"], -e["dur"]))
    out, stack = collections.Counter(), []
    for e in events:
        thread = (e["pid"], e["tid"])
        while stack and (stack[-1][0] != thread or
                         stack[-1][1]["ts"] + stack[-1][1]["dur"] <= e["ts"]):
            stack.pop()
        if stack:
            out[stack[-1][1]["name"]] -= e["dur"]
        out[e["name"]] += e["dur"]
        stack.append((thread, e))
    return out


def profile(name: str, film, kernel: str, depth: int, reps: int) -> list:
    scene = B._scene(name, *film)
    cfg = B._config(scene)
    p = prepare(scene, cfg)
    pipe = P.Pipeline(p, 0, cfg.tile_pixels, devices=1, sync=True)
    samples = pipe.tile * pipe.st.npasses
    calls = []

    def stage(label, fn, *a, **kw):
        if hasattr(fn, "lower") and kernel in label:
            calls.append((label, fn, a, kw))
        return fn(*a, **kw)

    B.pass_stages(p, pipe, 1, 0, stage)
    rows = []
    for label, fn, a, kw in calls:
        lines = source_lines(fn.lower(*a, **kw).compile().as_text(), depth)
        for _ in range(2):
            jax.block_until_ready(fn(*a, **kw))
        with tempfile.TemporaryDirectory() as tmp:
            with jax.profiler.trace(tmp):
                for _ in range(reps):
                    jax.block_until_ready(fn(*a, **kw))
            times = exclusive_times(Path(tmp), lines)
        by_line = collections.Counter()
        for inst, us in times.items():
            by_line[lines[inst] or f"({inst})"] += us
        scale = 1e3 / (reps * samples)  # us per `reps` calls -> ns per sample
        rows.append({"scene": name, "kernel": label, "samples_per_call": samples,
                     "ns_per_sample": sum(by_line.values()) * scale,
                     "lines": [{"source": k, "ns_per_sample": v * scale}
                               for k, v in by_line.most_common()]})
    return rows


def markdown(rows, top: int, load) -> str:
    out = [f"# Kernel profile: {rows[0]['scene']}" if rows else "# Kernel profile", "",
           f"Load before / during: {B._flag(load[0])} / {B._flag(load[1])} (1-minute load "
           "average / cores other processes used). ns per sample, exclusive per HLO "
           "instruction, by the source line that made it.", ""]
    for r in rows:
        out += [f"## {r['kernel']}: {r['ns_per_sample']:.1f} ns/sample "
                f"({r['samples_per_call']} samples per call)", "", "| ns | share | source |",
                "|---|---|---|"]
        out += [f"| {x['ns_per_sample']:.1f} | {x['ns_per_sample'] / r['ns_per_sample']:.0%} | "
                f"{x['source']} |" for x in r["lines"][:top]]
        out.append("")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", choices=B.SCENES)
    ap.add_argument("--film", default="256x256", help="WIDTHxHEIGHT (default 256x256)")
    ap.add_argument("--kernel", default="", help="only kernels whose label contains this")
    ap.add_argument("--depth", type=int, default=1, help="source lines of the call chain")
    ap.add_argument("--top", type=int, default=20)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--out", type=Path, default=B.ROOT / "results" / "bench")
    args = ap.parse_args()
    try:
        film = tuple(int(x) for x in args.film.lower().split("x"))
        assert len(film) == 2 and min(film) > 0
    except (ValueError, AssertionError):
        ap.error(f"--film: expected WIDTHxHEIGHT (e.g. 256x256), got {args.film!r}")
    load = B.Load()
    time.sleep(1.0)
    before = load.read()
    load.mark()
    rows = profile(args.scene, film, args.kernel, args.depth, args.reps)
    if not rows:
        ap.error(f"--kernel {args.kernel!r} matches no kernel of {args.scene}'s pass")
    loads = (before, load.read())
    text = markdown(rows, args.top, loads)
    stem = f"profile_{args.scene}_{film[0]}x{film[1]}"
    meta = run_metadata(config=vars(args) | {"film": film}, packages=("jaxmis", "jax", "jaxlib"))
    write_json(args.out / f"{stem}.json", {**meta, "load": loads, "result": rows})
    write_text(args.out / f"{stem}.md", text)
    print(text)


if __name__ == "__main__":
    main()
