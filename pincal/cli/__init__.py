"""The ``pincal`` command line: thin wrappers that parse arguments, call the
library and print. Each subcommand lives in its own module with a
``register(subparsers)`` function; :data:`COMMANDS` lists them in help order.

Exit codes: 0 success, 2 usage error, 3 invalid input data, 4 numerical
failure (no convergence, solver failure), 1 internal error, 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
import warnings
from collections.abc import Sequence

from pincal import __version__
from pincal.exceptions import PincalError, PincalWarning

__all__ = ["main", "build_parser", "COMMANDS"]

#: Subcommand modules (in pincal.cli), in the order ``pincal --help`` lists them.
COMMANDS: tuple[str, ...] = (
    "demo",
    "calibrate",
    "validate",
    "certify",
    "report",
    "export",
    "plan",
    "simulate",
    "perturb",
    "study",
    "urdf",
    "ik",
    "fk",
    "check",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pincal",
        description=(
            "Kinematic calibration of parallel robots (6-UPS hexapods) on Pinocchio, "
            "with L-infinity (minimax) and least-squares identification."
        ),
        epilog="Exit codes: 0 ok, 2 usage error, 3 invalid input, 4 numerical failure, 130 interrupted.",
    )
    parser.add_argument("--version", action="version", version=f"pincal {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="show Python tracebacks for unexpected errors"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"pincal.cli.{name}").register(sub)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001
    stream = file or sys.stderr
    if issubclass(category, PincalWarning):
        print(f"pincal: warning: {message}", file=stream)
    else:
        print(f"pincal: warning ({category.__name__}): {message}", file=stream)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.showwarning = _show_warning
    warnings.filterwarnings("default", category=PincalWarning)
    debug = args.debug or os.environ.get("PINCAL_DEBUG") == "1"
    try:
        code = args.func(args)
        return int(code or 0)
    except PincalError as err:
        print(f"pincal {args.command}: error: {err}", file=sys.stderr)
        if debug:
            traceback.print_exc()
        return err.exit_code
    except KeyboardInterrupt:
        print(f"pincal {args.command}: interrupted; no partial output was written", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as err:  # a bug: say so, show the traceback on request
        print(
            f"pincal {args.command}: internal error: {type(err).__name__}: {err}\n"
            "This is a bug in pincal; rerun with --debug for the traceback and report it.",
            file=sys.stderr,
        )
        if debug:
            traceback.print_exc()
        return 1


def entry_point() -> None:  # pragma: no cover - console script shim
    sys.exit(main())
