"""The ``vtcsuite`` command line.

Subcommands are registered in :data:`COMMANDS` (name -> (help, add_arguments, run)). Errors that
come from bad input (:class:`UsageError`, ``ValueError`` raised by the spec loader, a missing
file) exit with status 2 and a one-line message; nothing else is printed as a traceback unless
``--debug`` is given.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Dict, Tuple

__all__ = ["COMMANDS", "UsageError", "main"]


class UsageError(Exception):
    """Bad input from the user: printed as ``vtcsuite: error: ...``, exit status 2."""


def _theory_args(p: argparse.ArgumentParser):
    p.add_argument("--out", default="reports/theory", help="output folder (default: reports/theory)")


def _theory_run(args) -> int:
    from vtcsuite.analysis.theory_report import write_theory_report

    paths = write_theory_report(args.out)
    for path in paths:
        print(path)
    return 0


COMMANDS: Dict[str, Tuple[str, Callable, Callable]] = {
    "theory": ("write the theory figures (Figs. 1, 3, 4) and the Appendix C study", _theory_args, _theory_run),
}


def _register_optional():
    """Subcommands living in other modules register themselves into COMMANDS on import."""
    from vtcsuite.render import cli as render_cli  # noqa: F401  (adds render, verify)


def build_parser() -> argparse.ArgumentParser:
    _register_optional()
    parser = argparse.ArgumentParser(prog="vtcsuite", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show full tracebacks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (help_, add_args, run) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        add_args(p)
        p.set_defaults(_run=run)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (UsageError, ValueError, FileNotFoundError, FileExistsError, IsADirectoryError) as exc:
        if args.debug:
            raise
        print(f"vtcsuite {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vtcsuite: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover - use `python -m vtcsuite` (one COMMANDS registry)
    from vtcsuite.cli import main as _main

    sys.exit(_main())
