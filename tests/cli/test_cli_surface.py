"""The CLI's surface: every command and each one's options, as `tests/data/cli_surface.txt`
lists them. That file was written from the parser of 7b688af, before bench/cli/ was split
into one module per command group, plus `--version`: the split changed no command or option.
Options added since, each by the issue that asked for it: `--device` and `--precision` on
train, eval, table and compare; `cache du` and `cache gc`; `table --launcher`, its SLURM
options and `--dry-run` (issue 21)."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.cli.main import build_parser

SURFACE = Path(__file__).resolve().parents[1] / "data" / "cli_surface.txt"


def surface(parser: argparse.ArgumentParser, prefix: str = "trajset-bench") -> list[str]:
    """One line per command: its name, positionals, then its option strings, sorted."""
    options = sorted(s for a in parser._actions for s in a.option_strings)
    positionals = [
        a.dest for a in parser._actions if not a.option_strings and not isinstance(a, argparse._SubParsersAction)
    ]
    lines = [f"{prefix}: {' '.join(positionals + options)}"]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                lines += surface(sub, f"{prefix} {name}")
    return lines


def test_every_command_and_option_is_as_listed():
    assert surface(build_parser()) == SURFACE.read_text().splitlines()


def test_version(capsys):
    from bench import __version__
    from bench.cli.main import main

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"trajset-bench {__version__}"
