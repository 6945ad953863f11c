"""The `jaxmis` command line. Each subcommand is one `_add_<name>(subparsers)` function that
registers its parser and sets `run=<function(args) -> exit status>`; list it in `COMMANDS`."""

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

COMMANDS = []


def _command(add):
    COMMANDS.append(add)
    return add


@_command
def _add_toy(subparsers) -> None:
    parser = subparsers.add_parser(
        "toy",
        help="exact and empirical variances of MIS estimators on a 1D problem",
        description="Exact (quadrature) variances of the MIS heuristics and the optimal "
        "weights, and empirical variances of every estimator, for a 1D problem (JSON).",
    )
    parser.add_argument("problem", type=Path, help="problem description (JSON)")
    parser.add_argument("--power-beta", type=float, default=2.0, help="power heuristic exponent")
    parser.add_argument("--cutoff", type=float, default=0.1, help="cutoff heuristic threshold c")
    parser.add_argument("--json", type=Path, help="write the results here (atomically)")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument("--repetitions", type=int, default=10000, help="independent runs")
    parser.add_argument("--iterations", type=int, default=32, help="sample sets per run")
    parser.add_argument("--update", type=int, default=1, help="progressive update step U")
    parser.add_argument("--ridge", type=float, default=1.0, help="Fan et al.'s lambda")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(run=_run_toy)


def _run_toy(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # quadrature and variances in float64

    from . import io, toy

    try:
        data = json.loads(args.problem.read_text())
        toy.parse_problem(data)
    except (OSError, json.JSONDecodeError, toy.ProblemError) as error:
        print(f"jaxmis toy: {args.problem}: {error}", file=sys.stderr)
        return 2
    config = {
        "problem": str(args.problem),
        "beta": args.power_beta,
        "c": args.cutoff,
        "repetitions": args.repetitions,
        "iterations": args.iterations,
        "update": args.update,
        "ridge": args.ridge,
    }
    settings = {k: v for k, v in config.items() if k != "problem"}
    result = toy.report(data, seed=args.seed, progress=not args.no_progress, **settings)
    result["meta"] = io.run_metadata(command=["jaxmis", *args.argv], seed=args.seed, config=config)
    print(format_toy(result))
    if args.json is not None:
        io.write_json(args.json, result)
    return 0


def format_toy(result: dict) -> str:
    """The `jaxmis toy` result as a plain-text table (variances per iteration)."""
    lines = [
        f"F = {result['integral']:.10g}   alpha = {result['alpha']} ({result['alpha_status']})"
        f"   best technique: {result['best_technique']}",
        f"{'method':<15} {'exact var':>12} {'empirical var':>24} {'bias':>24}",
    ]
    for name, stats in result["empirical"].items():
        exact = result["variance"].get(name)
        exact = f"{exact:12.6g}" if exact is not None else f"{'':12}"
        lines.append(
            f"{name:<15} {exact} {stats['variance']:12.6g} ± {stats['variance_stderr']:<9.2g}"
            f" {stats['bias']:12.4g} ± {stats['mean_stderr']:<9.2g}"
        )
    return "\n".join(lines)


@_command
def _add_render(subparsers) -> None:
    from .render.command import add_render_parser

    add_render_parser(subparsers)


def build_parser() -> argparse.ArgumentParser:
    """The parser with every subcommand in `COMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="jaxmis", description="Optimal multiple importance sampling: 1D studies (toy) and "
        "a direct-illumination renderer with every MIS strategy (render).")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run `jaxmis` with `argv` (default `sys.argv[1:]`); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    return args.run(args)
