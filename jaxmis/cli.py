"""The `jaxmis` command line. Each subcommand is one `_add_<name>(subparsers)` function that
registers its parser and sets `run=<function(args) -> exit status>`; list it in `COMMANDS`.

Bad input ends a command before any work with one line on stderr and exit status 2; SIGINT and
SIGTERM end it with one line and status 130 / 143, leaving no partial or temporary files (every
result is written atomically, `jaxmis.io`; signals are handled by `jaxmis.interrupt`).
"""

import argparse
import contextlib
import json
import signal
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from .checks import MAX_BETA, MAX_SEED, integer, output_file, real
from .interrupt import Interrupted, check, end_process, interruptible, message

COMMANDS = []


class _Parser(argparse.ArgumentParser):
    """An `ArgumentParser` whose errors are one line (no usage block)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: {message}\n")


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
    parser.add_argument("--power-beta", type=real(0, MAX_BETA, low_open=True), default=2.0,
                        help="power heuristic exponent")
    parser.add_argument("--cutoff", type=real(0, 1, low_open=True), default=0.1,
                        help="cutoff heuristic threshold c")
    parser.add_argument("--json", type=output_file, help="write the results here (atomically)")
    parser.add_argument("--seed", type=integer(0, MAX_SEED), default=0, help="random seed")
    # sample variances need 2 repetitions; independent A/b and trained need 2 iterations
    parser.add_argument("--repetitions", type=integer(2), default=10000,
                        help="independent runs")
    parser.add_argument("--iterations", type=integer(2), default=32, help="sample sets per run")
    parser.add_argument("--update", type=integer(1), default=1, help="progressive update step U")
    parser.add_argument("--ridge", type=real(0), default=1.0, help="Fan et al.'s lambda")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(run=_run_toy)


def _run_toy(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)  # quadrature and variances in float64

    from . import io, toy

    try:
        data = json.loads(args.problem.read_text(encoding="utf-8"))
        toy.check_memory(toy.parse_problem(data), args.iterations)
    except UnicodeDecodeError as error:
        print(f"jaxmis toy: {args.problem}: not UTF-8 text ({error.reason} at byte "
              f"{error.start})", file=sys.stderr)
        return 2
    except RecursionError:
        print(f"jaxmis toy: {args.problem}: nested too deeply", file=sys.stderr)
        return 2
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
        try:
            io.write_json(args.json, result)
        except io.WriteError as error:
            print(f"jaxmis toy: {error}", file=sys.stderr)
            return 2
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
    parser = _Parser(
        prog="jaxmis", description="Optimal multiple importance sampling: 1D studies (toy) and "
        "a direct-illumination renderer with every MIS strategy (render).")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for add in COMMANDS:
        add(subparsers)
    return parser


@contextlib.contextmanager
def _one_line_warnings(prog: str):
    """Warnings print as `PROG: warning: MESSAGE`, without the source line that Python's
    default format adds (the message names the file and line that it is about)."""

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{prog}: warning: {message}", file=file or sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def main(argv: Sequence[str] | None = None) -> int:
    """Run `jaxmis` with `argv` (default `sys.argv[1:]`); returns the exit status.

    Without `argv` (as the `jaxmis` program), an interrupted run ends the process at once
    (`interrupt.end_process`): threads still compiling could hang or crash its teardown."""
    program = argv is None
    argv = list(sys.argv[1:] if program else argv)
    # the subcommand's name before parsing: building the parser imports JAX (seconds)
    command = next((a for a in argv if not a.startswith("-")), None)
    try:
        with interruptible(command):
            try:
                args = build_parser().parse_args(argv)
            except SystemExit as exit_:  # --help, or a one-line error (status 2)
                return int(exit_.code or 0)
            args.argv = argv
            check()  # a signal while the parser imported JAX
            with _one_line_warnings(f"jaxmis {args.command}"):
                return args.run(args)
    except KeyboardInterrupt as error:
        signum = error.signum if isinstance(error, Interrupted) else signal.SIGINT
        print(message(command, signum), file=sys.stderr)
        if program:
            end_process(128 + signum)
        return 128 + signum


if __name__ == "__main__":
    raise SystemExit(main())
