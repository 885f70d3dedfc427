"""The `trajset-bench` command line (also `python -m bench`): the parser, built from each
command group's module, and `main`.

Every error a user can cause (bad path, malformed file, unknown name) is printed as one line
naming the dataset, the file and the problem, with exit status 2.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Sequence

from bench.cli import cache, data, evaluate, inputs, leaderboard, tables, train
from bench.cli.options import EXIT_USER_ERROR, OneLineParser
from bench.core.errors import BenchError
from bench.version import __version__


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for the `--help` tests)."""
    parser = OneLineParser(
        prog="trajset-bench",
        description="The `trajset-bench` command line (also `python -m bench`). Re-run the tables of "
        "'Motion Prediction using Trajectory Sets and Self-Driving Domain Knowledge'.",
    )
    parser.add_argument(
        "--register",
        action="append",
        default=[],
        metavar="NAME=MODULE:OBJECT",
        help="register a method of your own for this command, the registry line given on the command line "
        "(e.g. soft_cover=examples.soft_cover:SoftCoverHead; MODULE may be importable from the current folder); "
        "repeatable",
    )
    parser.add_argument("--version", action="version", version=f"trajset-bench {__version__}")
    parser.add_argument(
        "--debug",
        action="store_true",
        help="on an error, print the traceback (of a registered method that raised, its own) before the "
        "one-line message",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    data.add_parser(sub)
    evaluate.add_parser(sub)
    train.add_parser(sub)
    inputs.add_parser(sub)
    tables.add_parser(sub)
    leaderboard.add_parser(sub)
    cache.add_parser(sub)
    return parser


def _register(items: Sequence[str]) -> None:
    """Apply `--register NAME=MODULE:OBJECT` options (`bench.core.registry.register`)."""
    from bench.core.registry import register

    for item in items:
        name, sep, target = item.partition("=")
        if not sep or not name or not target:
            raise BenchError(f"--register takes NAME=MODULE:OBJECT, got {item!r}")
        register(name, target)


def _global_options(argv: Sequence[str]) -> argparse.Namespace:
    """`--register` and `--debug`, read before the parser is built: a registered method must
    be among the choices of every option that takes a method name (`eval --method`), and
    those choices are fixed when the parser is built. Only the exact spellings count here
    (no abbreviations), so a subcommand's own option is never taken for one."""
    early = OneLineParser(prog="trajset-bench", add_help=False, allow_abbrev=False)
    early.add_argument("--register", action="append", default=[])
    early.add_argument("--debug", action="store_true")
    known, _ = early.parse_known_args(argv)
    return known


def _report(exc: BenchError, debug: bool) -> None:
    """The error `exc` on stderr: with `--debug` its traceback first (with the chained
    exception of the user's code that caused it), then the one line."""
    if debug:
        traceback.print_exception(exc)
    print(f"trajset-bench: error: {exc.one_line()}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        early = _global_options(argv)
    except SystemExit as exc:  # `--register` without a value, already printed on one line (2)
        return exc.code if isinstance(exc.code, int) else EXIT_USER_ERROR
    try:
        _register(early.register)
    except BenchError as exc:
        _report(exc, early.debug)
        return EXIT_USER_ERROR
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error, already printed on one line (2)
        return exc.code if isinstance(exc.code, int) else EXIT_USER_ERROR
    try:
        return int(args.func(args))
    except BenchError as exc:
        _report(exc, args.debug)
        return EXIT_USER_ERROR
    except OSError as exc:  # the file system refused a path: read-only, full disk, a file where a folder belongs
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"trajset-bench: error: {where}{exc.strerror or exc}".replace("\n", " "), file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("trajset-bench: interrupted", file=sys.stderr)
        return 130
