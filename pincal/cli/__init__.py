"""The ``pincal`` command line: thin wrappers that parse arguments, call the
library and print. Each subcommand lives in its own module with a
``register(subparsers)`` function; :data:`COMMANDS` lists them in help order.

Exit codes: 0 success, 2 usage error, 3 invalid input data, 4 numerical
failure (no convergence, solver failure), 5 file system (a file could not be
read or written: not found, permission, read-only, no space, too large, not a regular
file), 6 out of memory, 1 internal error (a bug), 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
import warnings
from collections.abc import Sequence

from pincal.exceptions import PincalError, PincalWarning

__all__ = ["main", "build_parser", "COMMANDS"]

#: Subcommand modules (in pincal.cli) in the order ``pincal --help`` lists them, with the
#: one-line help shown there (each module's ``register`` gives the same line).
COMMANDS: dict[str, str] = {
    "demo": "calibrate the paper's robot end to end in simulation (start here)",
    "calibrate": "identify the geometry from measured poses (L-infinity, least squares or L1)",
    "validate": "check a calibration on measured poses not used in the fit",
    "certify": "bound the calibrated robot's pose error over the whole workspace (guaranteed "
               "and statistical certificates)",
    "report": "write a self-contained HTML report (and PNGs) of a calibration folder",
    "export": "export a calibrated geometry: URDF, control JSON, ROS 2 parameters, Python, C",
    "compensate": "corrected commands for a controller that keeps its nominal model (poses or a "
                  "grid)",
    "plan": "design measurement poses (random, factorial, coordinate exchange)",
    "simulate": "simulate instrument measurements of an actual robot at planned poses",
    "perturb": "make an 'actual' geometry: nominal plus a paper error table or random errors",
    "study": "reproduce the paper's simulation study (Figures 4-10, Table 7)",
    "urdf": "write the URDF (and its closure sidecar) of a geometry",
    "ik": "inverse kinematics: poses -> actuator readings",
    "fk": "forward kinematics: actuator readings -> poses",
    "check": "validate a geometry, URDF, closure sidecar or CSV file and summarise it",
}


#: The exit codes, as ``pincal --help`` prints them (the README lists the same).
EXIT_CODES = ("Exit codes: 0 ok, 2 usage error, 3 invalid input, 4 numerical failure, "
              "5 a file could not be read or written (not found, permission, read-only, no "
              "space, too large, not a regular file), 6 out of memory, 1 internal error (a bug), "
              "130 interrupted.")


class _Version(argparse.Action):
    """``--version``, looking the version up only when asked (it costs an import)."""

    def __call__(self, parser, namespace, values, option_string=None):  # noqa: ANN001
        import pincal

        print(f"pincal {pincal.__version__}")
        parser.exit()


def build_parser(command: str | None = None, *, full: bool = False) -> argparse.ArgumentParser:
    """The argument parser. Only ``command``'s module is imported and given its options
    (all of them with ``full``), so ``pincal --help`` and ``pincal COMMAND --help`` import
    only what they show."""
    parser = argparse.ArgumentParser(
        prog="pincal",
        description=(
            "Kinematic calibration of parallel robots (6-UPS hexapods) on Pinocchio, "
            "with L-infinity (minimax) and least-squares identification."
        ),
        epilog=EXIT_CODES,
    )
    parser.add_argument("--version", action=_Version, nargs=0, help="show the version and exit")
    parser.add_argument(
        "--debug", action="store_true", help="show Python tracebacks for unexpected errors"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, text in COMMANDS.items():
        if full or name == command:
            importlib.import_module(f"pincal.cli.{name}").register(sub)
        else:
            sub.add_parser(name, help=text, add_help=False)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (the first word that is one), if any."""
    for word in argv:
        if word in COMMANDS:
            return word
        if not word.startswith("-"):
            return None
    return None


def _show_warning(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001
    stream = file or sys.stderr
    if issubclass(category, PincalWarning):
        print(f"pincal: warning: {message}", file=stream)
    else:
        print(f"pincal: warning ({category.__name__}): {message}", file=stream)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    warnings.showwarning = _show_warning
    warnings.filterwarnings("default", category=PincalWarning)
    debug = args.debug or os.environ.get("PINCAL_DEBUG") == "1"
    from pincal.cli.common import WORKLOAD

    WORKLOAD.clear()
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
    except OSError as err:  # an OSError no lower layer named: still the user's file system
        from pincal.exceptions import FileSystemError

        if isinstance(err, BrokenPipeError):
            return 0
        fs = FileSystemError.from_os_error(err, action="read or write")
        print(f"pincal {args.command}: error: {fs}", file=sys.stderr)
        if debug:
            traceback.print_exc()
        return fs.exit_code
    except MemoryError:
        from pincal.cli.common import out_of_memory_message
        from pincal.exceptions import ResourceError

        print(f"pincal {args.command}: error: {out_of_memory_message()}", file=sys.stderr)
        if debug:
            traceback.print_exc()
        return ResourceError.exit_code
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
