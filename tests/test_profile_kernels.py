"""benchmarks/profile_kernels.py: HLO instructions attributed to their jaxmis source lines,
exclusive times of nested trace events."""

import gzip
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import profile_kernels as PK  # noqa: E402
from jaxmis.render import bsdf  # noqa: E402


def test_instructions_map_to_the_function_that_made_them():
    x = jnp.linspace(0.1, 0.9, 64)
    hlo = jax.jit(bsdf.fresnel_conductor).lower(x, x + 1.0, x).compile().as_text()
    lines = PK.source_lines(hlo, depth=1)
    named = [s for s in lines.values() if s]
    assert named and all(s.startswith("bsdf.py:") and s.endswith("fresnel_conductor")
                         for s in named)


def test_exclusive_times_subtract_nested_events_on_the_same_thread(tmp_path):
    def event(name, ts, dur, tid=1):
        return {"ph": "X", "name": name, "ts": ts, "dur": dur, "pid": 1, "tid": tid}

    events = [event("cond", 0, 100), event("fusion.1", 10, 30), event("fusion.2", 50, 20),
              event("fusion.3", 20, 40, tid=2), event("other", 0, 500)]
    with gzip.open(tmp_path / "x.trace.json.gz", "wt") as f:
        json.dump({"traceEvents": events}, f)
    times = PK.exclusive_times(tmp_path, {"cond", "fusion.1", "fusion.2", "fusion.3"})
    assert times == {"cond": 50, "fusion.1": 30, "fusion.2": 20, "fusion.3": 40}
