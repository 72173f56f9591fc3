"""``pincal report``: the HTML report of a calibration result folder."""

from __future__ import annotations

import argparse

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report",
        help="write a self-contained HTML report (and PNGs) of a calibration folder",
        description=(
            "Read RESULT_DIR (the folder of pincal calibrate or its calibrated.yaml, or a folder "
            "of such folders, e.g. pincal demo's) and write RESULT_DIR/report.html with figures "
            "in RESULT_DIR/figures: summary, validation indicators, per-pose error bars, "
            "histograms, singular values, identified parameters, warnings, provenance, the "
            "certificate and a 3-D view of the robot."
        ),
    )
    p.add_argument("result_dir", metavar="RESULT_DIR")
    p.add_argument("--title")
    p.add_argument("--no-scene", action="store_true", help="leave out the 3-D view")
    p.add_argument("--force", action="store_true",
                   help="overwrite an existing RESULT_DIR/report.html (and its figures)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pincal.report.html import build_report

    folder = Path(args.result_dir)
    if folder.is_file():  # a calibration's calibrated.yaml or calibration.json
        folder = folder.parent
    from pincal.io.atomic import check_writable

    # As every command: an existing output is replaced only with --force (before any figure).
    check_writable(folder / "report.html", force=args.force)
    path = build_report(folder, title=args.title, scene=not args.no_scene)
    from pincal.calibration import RECORD_FILE, Calibration

    if (folder / RECORD_FILE).is_file():
        cal = Calibration.read(folder)
        if not cal.has_geometry:
            print(f"note: {folder} has no calibrated geometry ({cal.no_geometry_reason}); the "
                  f"report shows the {cal.model} {cal.after_model}'s fit and parameters, no 3-D "
                  "view, validation or certificate")
    print(f"wrote {path}")
    return 0
