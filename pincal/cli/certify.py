"""``pincal certify``: accuracy certificates of a calibration over the whole workspace."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from pincal.choices import CERTIFIED_INSTRUMENTS as INSTRUMENTS
from pincal.cli.common import CALIBRATION_HELP
from pincal.exceptions import InputError, UsageError

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "certify",
        help="bound the calibrated robot's pose error over the whole workspace (guaranteed and "
             "statistical certificates)",
        description=(
            "Read CALIBRATION (the folder `pincal calibrate` wrote, or its calibrated.yaml; the "
            "record holds the measurements it was calibrated from) and bound the pose error of "
            "the robot "
            "driven by the calibrated geometry anywhere in its workspace. Guaranteed: with every "
            "measured coordinate in error by at most --instrument-bound-mm, the parameters "
            "consistent with the data form a polytope; the worst case over it is found by linear "
            "programs at the workspace's corners, faces, random poses and by local ascent, then "
            "proven over the whole workspace box by branch and bound (the proven bound, the "
            "largest bound attained at a pose and their ratio, the gap, are reported). "
            "Statistical: with Gaussian noise (--sigma-mm, or estimated from the residuals), a "
            "band that holds at every pose at once with probability --confidence (Scheffe). "
            "Writes PNG maps of the bounds and then DIR/certificate.json (the certificate's "
            "record) into the calibration folder."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "instruments (default: from the measurements: pose when they hold orientations, "
            "position when positions only): points = targets on the platform measured as points "
            "(a CMM or tracker; the pose is their rigid fit, as `pincal simulate`'s default: "
            "name it for such data), EPS bounds each point coordinate; pose = a 6-D tracker, EPS "
            "bounds each position component and --instrument-bound-deg each component of the "
            "rotation-vector error (default: EPS divided by the calibration's rot weight); "
            "position = one target, positions only.\n"
            "Exit codes: 0 certified (a group the measurements do not determine is reported as "
            "UNBOUNDED); 3 when the bound is inconsistent with the measurements (then nothing is "
            "written, an existing certificate.json is left as it was) or nothing is "
            "determined; 4 when the linearisation cannot be trusted over the consistent "
            "parameters (the files are still written and say why); 2 usage errors."
        ),
    )
    p.add_argument("directory", metavar="CALIBRATION", help=CALIBRATION_HELP)
    p.add_argument("--instrument-bound-mm", type=float, metavar="EPS",
                   help="bound of the instrument's error per measured coordinate [mm] "
                        "(guaranteed certificate; omit for the statistical one only)")
    p.add_argument("--instrument-bound-deg", type=float, metavar="A",
                   help="pose instrument: bound of each rotation-vector component [deg]")
    p.add_argument("--confidence", type=float, default=0.95, metavar="P",
                   help="confidence of the statistical certificate (default 0.95)")
    p.add_argument("--sigma-mm", type=float, metavar="S",
                   help="Gaussian noise standard deviation per coordinate [mm] (default: "
                        "estimated from the residuals); a pose instrument's rotation components "
                        "get S times the angle/length ratio of the bounds (default 1/rot weight)")
    p.add_argument("--instrument", choices=INSTRUMENTS, default=None,
                   help="what was measured (default: from the calibration's measurements: pose "
                        "when they hold orientations, position when positions only; give "
                        "points for poses fitted to measured targets, e.g. pincal simulate's "
                        "default)")
    p.add_argument("--targets-mm", metavar="X,Y,Z;...",
                   help="points instrument: target positions on the platform [mm] (default: "
                        "pincal simulate's four targets)")
    p.add_argument("--measurements", metavar="FILE",
                   help="a check only: refuse unless FILE is (byte for byte, by SHA-256) one of "
                        "the measurement files the calibration was fitted to. The certificate "
                        "always uses the measurements kept in the calibration's record (every "
                        "file of it, outliers left out as in the fit)")
    p.add_argument("--samples", type=int, default=600, metavar="N",
                   help="random workspace poses searched by the guaranteed certificate "
                        "(default 600; corners and face centres are always included)")
    p.add_argument("--map-resolution", type=int, default=11, metavar="N",
                   help="grid points per axis of each map (default 11; 0: no maps)")
    p.add_argument("--max-condition", type=float, default=None, metavar="C",
                   help="largest leg-Jacobian condition number of a commandable pose (a URDF "
                        "robot: of its closure Jacobian at a configuration; default as pincal "
                        "plan)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the search (default 0)")
    p.add_argument("--no-proof", action="store_true",
                   help="skip the branch and bound: the workspace maximum of the guaranteed "
                        "bound is then found by search only (proven at the searched poses); "
                        "implied for a URDF robot, which has no rigorous remainder to prove with")
    p.add_argument("--proof-time", type=float, default=100.0, metavar="S",
                   help="time budget of the branch and bound [s] (default 100); a shorter "
                        "budget leaves a larger gap, and one too short to bound every cell "
                        "leaves the search's bound, marked not proven")
    p.add_argument("--proof-cells", type=int, default=40000, metavar="N",
                   help="cell budget of the branch and bound (default 40000; unlike the time "
                        "budget, the same on every machine)")
    p.add_argument("--proof-tolerance", type=float, default=0.2, metavar="T",
                   help="stop the branch and bound once the proven bound is within 1 + T of "
                        "the largest bound attained at a pose (default 0.2)")
    p.add_argument("--frame", choices=("instrument", "base"), default=None,
                   help="when the calibration identified measurement frames (instrument, "
                        "target), the frames the pose error is bounded in: instrument (a "
                        "hexapod's default: the robot as the instrument sees it, at the "
                        "calibrated instrument_T_base of the first session and output_T_target "
                        "-- what you get when you convert the instrument's poses with them; "
                        "with positions only the platform frame stays calibrate's) or base "
                        "(calibrate's frames, fixed by the joints' best fits to the nominal "
                        "ones; their own uncertainty is then part of the bound; a URDF "
                        "robot's only one)")
    p.add_argument("--force", action="store_true", help="overwrite an existing certificate.json")
    p.set_defaults(func=run)


def _positive(value: float | None, option: str, unit: str, required: bool = False) -> float | None:
    if value is None:
        if required:
            raise UsageError(f"{option} is required")
        return None
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"{option} {value}: expected a positive number of {unit}")
    return float(value)


def _fitted_files(cal: Any) -> list[tuple[str, str | None]]:
    """(path, SHA-256) of each measurement file the calibration was fitted to: ``pincal
    calibrate`` records them as the inputs ``measurements``, ``measurements_2``, ... of its
    provenance (the front door as ``measurements``); else the record's own measurements."""
    import re

    inputs = (cal.provenance or {}).get("inputs", {}) or {}
    roles = sorted((r for r in inputs if re.fullmatch(r"measurements(_[0-9]+)?", r)),
                   key=lambda r: int(r.partition("_")[2] or 1))
    files = [(str(inputs[r].get("path") or ""), inputs[r].get("sha256")) for r in roles]
    if not files and cal.measurements.source:
        files = [(cal.measurements.source, cal.measurements.checksum)]
    return files


def _check_is_a_fitted_file(cal: Any, given: str, fitted: list[tuple[str, str | None]],
                            folder: Path) -> None:
    """``--measurements FILE``: refuse a file that is not one of the calibration's inputs."""
    from pincal.provenance import sha256_file

    names = ", ".join(f for f, _ in fitted) or "measurements given in memory"
    if not any(sha for _, sha in fitted):
        raise InputError(f"cannot be checked: the record ({folder / 'calibration.json'}) holds no "
                         f"checksum of the measurements it was fitted to ({names}); certify "
                         "without --measurements (the record holds those measurements)",
                         source=given)
    sha = sha256_file(given)
    if any(sha == recorded for _, recorded in fitted):
        return
    held_out = ((cal.provenance or {}).get("inputs", {}) or {}).get("validation") or {}
    what = (f"the calibration's held-out validation file ({held_out.get('path')}), not one it "
            "was fitted to" if held_out.get("sha256") == sha else
            "not one of the files the calibration was fitted to (its SHA-256 matches none of "
            f"theirs in {folder / 'calibration.json'})")
    raise InputError(f"{what}; it was fitted to {names}. The certificate always uses the "
                     "measurements kept in the record: omit --measurements, or give one of "
                     "those files to check it", source=given)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from pincal.cli.common import calibration_arg
    from pincal.units import to_si
    from pincal.workflow import certify, write_certificate

    eps_mm = _positive(args.instrument_bound_mm, "--instrument-bound-mm", "millimetres")
    ang_deg = _positive(args.instrument_bound_deg, "--instrument-bound-deg", "degrees")
    sigma_mm = _positive(args.sigma_mm, "--sigma-mm", "millimetres")
    if not 0 < args.confidence < 1:
        raise UsageError(f"--confidence {args.confidence}: expected a probability between 0 and 1, "
                         "e.g. 0.95")
    if args.samples < 0 or args.map_resolution < 0 or args.map_resolution == 1:
        raise UsageError("--samples must be >= 0 and --map-resolution 0 or at least 2")
    if not (math.isfinite(args.proof_time) and args.proof_time > 0):
        raise UsageError(f"--proof-time {args.proof_time}: expected a positive number of seconds")
    if args.proof_cells < 1:
        raise UsageError(f"--proof-cells {args.proof_cells}: expected a positive number of cells")
    if not (math.isfinite(args.proof_tolerance) and args.proof_tolerance > 0):
        raise UsageError(f"--proof-tolerance {args.proof_tolerance}: expected a positive number, "
                         "e.g. 0.15")
    if ang_deg is not None and eps_mm is None:
        raise UsageError("--instrument-bound-deg needs --instrument-bound-mm too")
    if args.targets_mm is not None and args.instrument != "points":
        raise UsageError("--targets-mm applies to --instrument points only (give it)")
    targets = None
    if args.targets_mm is not None:
        from pincal.cli.simulate import _targets as parse

        targets = parse(args.targets_mm)
    cal = calibration_arg(args.directory)
    cal.require_geometry("pincal certify")
    folder = Path(args.directory)
    if not folder.is_dir():
        folder = folder.parent
    from pincal.io.atomic import check_writable

    check_writable(folder / "certificate.json", force=args.force)
    meas = cal.fit_measurements
    fitted = _fitted_files(cal)
    meas_path = " + ".join(f for f, _ in fitted) or meas.source or "the calibration's measurements"
    if args.measurements is not None:
        _check_is_a_fitted_file(cal, args.measurements, fitted, folder)
    from pincal.workflow import default_instrument

    instrument = args.instrument or default_instrument(meas)
    if meas.position_only and instrument != "position":
        raise UsageError(f"{meas_path} holds positions only: use --instrument position")
    if not meas.position_only and instrument == "position":
        raise UsageError(f"{meas_path} holds full poses: --instrument position is for "
                         "position-only measurements")
    if ang_deg is not None and instrument != "pose":
        raise UsageError("--instrument-bound-deg applies to --instrument pose only")
    from pincal.exceptions import ConvergenceError

    try:
        cert = certify(cal, None if eps_mm is None else float(to_si(eps_mm, "mm")),
                       instrument=instrument,
                       angle_bound=None if ang_deg is None else float(to_si(ang_deg, "deg")),
                       confidence=args.confidence,
                       sigma=None if sigma_mm is None else float(to_si(sigma_mm, "mm")),
                       targets=targets, samples=args.samples,
                       map_resolution=args.map_resolution, max_condition=args.max_condition,
                       seed=args.seed, prove=not args.no_proof, proof_time=args.proof_time,
                       proof_tolerance=args.proof_tolerance, proof_cells=args.proof_cells,
                       frame=args.frame)
    except ConvergenceError as err:
        raise err.naming(
            f"certifying {args.directory}", (),
            "nothing was written. A robot that does not assemble somewhere cannot be certified "
            "there: a smaller --max-condition keeps the certified workspace further from "
            "singularities (where assembly fails first); if the measured poses are the ones "
            "named, calibrate from poses further from singularities (pincal plan "
            "--max-condition) or with a smaller perturbation") from None
    cert.options.update({"instrument_bound_mm": eps_mm, "instrument_bound_deg": ang_deg,
                         "sigma_mm": sigma_mm})
    # An inconsistent guaranteed certificate is no certificate: write nothing (a
    # certificate.json left behind, or replaced, could be taken for one).
    inconsistent = cert.guaranteed is not None and cert.guaranteed.status == "inconsistent"
    written = [] if inconsistent else write_certificate(cert, folder, force=args.force)
    g0 = cert.guaranteed
    urdf = cal.mechanism == "urdf"
    what = ("placement model" if urdf else "physical model") + (
        " with actuator gains" if cal.options.get("gains") else "")
    if cal.frames.identified:
        what += " and the identified " + " and ".join(f"{f} frame" for f in cal.frames.identified)
    ident = g0.identifiable if g0 is not None else None
    count = (f"{ident[0]} of {ident[1]} parameters identifiable" +
             (f", {ident[2]} " + ("redundant ones held at their calibrated values" if urdf
                                  else "gauge directions fixed") if ident[2] else "")) if ident else \
        f"{len(cal.parameters)} parameters"
    print(f"pincal certify: the {len(meas)} measurements {folder} was fitted to ({meas_path}"
          f"{', kept in its record' if args.measurements is None else ''}); the deployed geometry "
          f"re-linearised with the {what} ({count}; calibrate: {cal.rank} of "
          f"{len(cal.parameters)})")
    if cert.frame_note:
        print(f"frame (--frame {cert.error_frame}): {cert.frame_note}")
    if args.measurements is not None:
        print(f"--measurements {args.measurements}: one of the files it was fitted to (SHA-256 "
              "matches)")
    if cal.model not in ("physical", "placement"):
        print(f"note: the calibration used the {cal.model} model; what is certified is "
              "the geometry it wrote out")
    n_targets = len(targets) if targets is not None else 4
    inst = {"points": f"points ({n_targets} targets, rigid fit)",
            "pose": "pose (each pose component measured)", "position": "position only"}
    print(f"instrument: {inst[instrument]}" + ("" if args.instrument else (
        " (from the measurements: they hold " + ("positions only" if meas.position_only else
                                                 "orientations") + "; --instrument to choose)")))
    if not args.instrument and instrument == "pose" and eps_mm is not None:
        print("note: the bound is read as each pose component's (a 6-D probe); if the poses "
              "are fits to measured points (a CMM, a tracker with several targets), say "
              "--instrument points: the bound is then each point coordinate's, and the pose "
              "errors it allows differ")
    space = next((c.search.get("workspace") for c in (cert.guaranteed, cert.statistical)
                  if c is not None and c.search.get("workspace")), None)
    if space:
        print(f"workspace: {space}" + ("" if args.map_resolution == 0 or
                                       len(cal.calibrated.actuated_joints) >= 2 else
                                       " (one joint: no maps)"))
    msgs: list[str] = []
    numerical: list[str] = []

    def group_lines(c, with_norm: bool) -> None:  # noqa: ANN001
        for name, unit in (("position", "mm"), ("orientation", "deg")):
            gb = c.groups[name]
            if gb.unbounded:
                print(f"  {name:<11s} UNBOUNDED (the measurements do not determine it)")
                continue
            v = gb.bound * 1e3 if unit == "mm" else np.degrees(gb.bound)
            extra = ""
            if with_norm:
                n = gb.norm_bound * 1e3 if unit == "mm" else np.degrees(gb.norm_bound)
                what = "length of the error vector" if unit == "mm" else "rotation angle"
                extra = f"; {what} <= {n:.6g} {unit}"
            print(f"  {name:<11s} <= {v:.6g} {unit}   (worst component {gb.worst_component}{extra})")

    g = cert.guaranteed
    if g is not None:
        if g.status in ("certified", "partial"):
            print(f"guaranteed (every measured coordinate within {eps_mm:g} mm"
                  + (f", rotations within {ang_deg:g} deg" if ang_deg else "") + "):")
            group_lines(g, True)
            gp, go = g.groups["position"], g.groups["orientation"]
            rem = [f"{gb.remainder * 1e3:.2e} mm" if k == "position" else
                   f"{np.degrees(gb.remainder):.2e} deg"
                   for k, gb in (("position", gp), ("orientation", go)) if not gb.unbounded]
            print(f"  linearisation remainder at the worst pose {' / '.join(rem)}; search: "
                  f"{g.search['structured_poses']} corner/face poses + "
                  f"{g.search['random_samples']} random poses, "
                  f"{g.search['time_polytope_s'] + g.search['time_search_s']:.2f} s")
            pf = g.search.get("proof")
            bounded = [gb for gb in (gp, go) if not gb.unbounded]
            if pf and not all(gb.proven for gb in bounded):
                print(f"  the branch and bound was stopped by the {pf['stopped_by']} after "
                      f"{pf['cells_evaluated']} cells ({pf['time_s']:.1f} s) before it had "
                      "bounded every cell: the bound above is the search's, proven only at the "
                      "searched poses (a larger --proof-time / --proof-cells proves it over the "
                      "box)")
            elif pf:
                gaps = ", ".join(f"{k} {gb.gap:.3f}" for k, gb in (("position", gp),
                                                                    ("orientation", go))
                                 if not gb.unbounded)
                att = [f"{gb.attained * 1e3:.6g} mm" if k == "position" else
                       f"{np.degrees(gb.attained):.6g} deg"
                       for k, gb in (("position", gp), ("orientation", go)) if not gb.unbounded]
                done = "within the tolerance" if all(
                    gb.proof_complete for gb in (gp, go) if not gb.unbounded) else \
                    (f"not converged: stopped by the {pf['stopped_by']}, so the proven bound "
                     "is the largest open cell's, above what a longer --proof-time would prove")
                print(f"  proven over the whole workspace box (branch and bound, "
                      f"{pf['cells_evaluated']} cells, {pf['time_s']:.1f} s, {done}); largest "
                      f"bound attained at a pose {' / '.join(att)}; gap proven/attained {gaps}")
            else:
                if g.search.get("proof_unavailable"):
                    print(f"  {g.search['proof_unavailable']}; linearisation remainder: "
                          f"{g.search.get('remainder', '')} (not rigorous)")
                else:
                    print("  workspace maximum found by search, proven only at the searched "
                          "poses (--no-proof)")
                lm = g.search.get("worst_pose_is_local_maximum", {})
                if lm:
                    print("  worst poses are local maxima (first-order check): "
                          + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in lm.items()))
            if g.status == "partial":
                print(f"  note: {g.message}")
        else:
            print(f"guaranteed: {g.status.upper()}: {g.message}")
            if g.conflicts:
                shown = ", ".join(f"{c['measurement']} {c['component']}" for c in g.conflicts[:10])
                more = f" and {len(g.conflicts) - 10} more" if len(g.conflicts) > 10 else ""
                print(f"  conflicting measurements: {shown}{more}")
                print(f"  smallest consistent bound: {g.min_consistent_bound * 1e3:.5g} mm")
            for u in g.unbounded[:3]:
                print(f"  unidentified combination: {u['combination']}")
            if g.conflicts:
                short = (f"the instrument bound {eps_mm:g} mm is inconsistent with {meas_path} "
                         f"(smallest consistent bound {g.min_consistent_bound * 1e3:.5g} mm; "
                         f"conflicting: "
                         f"{', '.join(c['measurement'] + ' ' + c['component'] for c in g.conflicts[:5])}"
                         f"{' ...' if len(g.conflicts) > 5 else ''}); nothing was written"
                         + (f" ({folder / 'certificate.json'} is unchanged)"
                            if (folder / "certificate.json").exists() else ""))
            elif g.status == "unbounded":
                short = "the measurements do not determine the pose error (see above)"
            else:
                short = g.message
            (numerical if g.status == "nonlinear" else msgs).append(short)
    s = cert.statistical
    if s is not None:
        if s.status in ("certified", "partial"):
            how = "estimated from the residuals" if s.sigma_estimated else "given"
            print(f"statistical ({100 * s.confidence:g} % simultaneous over the workspace, sigma "
                  f"{s.sigma * 1e3:.4g} mm {how}, k = {s.k:.3f}):")
            group_lines(s, False)
            if s.status == "partial":
                print(f"  note: {s.message}")
        else:
            print(f"statistical: {s.status.upper()}: {s.message}")
            msgs.append("statistical certificate unbounded (see above)")
    if written:
        print("wrote " + ", ".join(str(p) for p in written))
    if msgs:
        raise InputError("no finite certificate: " + " | ".join(msgs))
    if numerical:
        from pincal.exceptions import NumericalError

        raise NumericalError("no guaranteed certificate: " + " | ".join(numerical))
    return 0
