"""Run `jaxmis toy` on the shipped 1D problems (the paper's Fig. 2, p3 close to / far from f).

Writes `results/toy/<problem>.json`; `toy_table.py` and `weights_figure.py` read them.
"""

import os
import sys
from pathlib import Path

from jaxmis.cli import main

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ("toy_close", "toy_far")
SETTINGS = ["--repetitions", "20000", "--iterations", "32", "--seed", "0"]


def run() -> int:
    for name in PROBLEMS:
        problem = os.path.relpath(ROOT / "experiments" / f"{name}.json")  # recorded in the JSON
        out = os.path.relpath(ROOT / "results" / "toy" / f"{name}.json")
        print(f"== {name}")
        status = main(["toy", problem, "--json", out, *SETTINGS])
        if status:
            return status
    return 0


if __name__ == "__main__":
    sys.exit(run())
