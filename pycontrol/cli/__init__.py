"""Command line: ``pycontrol <command>`` (also ``python -m pycontrol``).

Thin by design: each sub-command parses its arguments and calls the library; imports
are lazy so ``--help`` is instant. Expected failures (bad input, refused FMU calls)
print a clear message and exit 2, never a traceback.

The options every command shares have the same names and defaults everywhere
(:data:`SHARED_OPTIONS`; docs/cli.md lists them and a test checks both): ``--out``,
``--jobs``, ``--fmu``, ``--cache``, ``--no-cache``, ``--set``, ``--quiet``, ``--verbose``.

The package: :mod:`.options` (the shared options and what they resolve to),
:mod:`.scenario_commands` and :mod:`.tool_commands` (the commands), :mod:`.parser` (the
argument parser and docs/cli.md's tables); here :func:`main`, the entry point.
"""

from __future__ import annotations

import sys
from pathlib import Path

from pycontrol.cli import options
from pycontrol.cli.options import SHARED_OPTIONS
from pycontrol.cli.parser import EXIT_CODES, _parser, markdown
from pycontrol.cli.scenario_commands import _fit_lines
from pycontrol.errors import ContourError

__all__ = ["EXIT_CODES", "PROCESS_COMMANDS", "SHARED_OPTIONS", "_fit_lines", "_parser", "main", "markdown"]

#: The commands that start worker processes: ``--cache`` reaches those through
#: ``$PYCONTROL_CACHE`` too (in this process it is passed: :func:`pycontrol.cache.using`).
PROCESS_COMMANDS = ("sweep", "table1")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pycontrol`` console script; returns the exit code."""
    import os

    args = _parser().parse_args(argv)
    if args.quiet and args.verbose:
        print(f"pycontrol {args.command}: error: --quiet and --verbose together", file=sys.stderr)
        return 2
    options._verbosity = 0 if args.quiet else 2 if args.verbose else 1
    from pycontrol.cache import Cache, using

    before = os.environ.get("PYCONTROL_CACHE")
    folder = getattr(args, "cache", None)
    if folder and args.command in PROCESS_COMMANDS:  # their worker processes find it so
        os.environ["PYCONTROL_CACHE"] = str(Path(folder).expanduser())
    try:
        with using(Cache(folder) if folder else None):  # the compiled kernels follow --cache
            return args.run(args)
    except ContourError as exc:
        print(f"pycontrol {args.command}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if before is None:
            os.environ.pop("PYCONTROL_CACHE", None)
        else:
            os.environ["PYCONTROL_CACHE"] = before
