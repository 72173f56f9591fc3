"""The demo: the paper's robot calibrated end to end, in simulation, in seconds.

1. The nominal robot is the paper's (``seed-hexapod``); the "actual" robot has
   the paper's Table 2 errors.
2. 32 measurement poses: 16 corners of the workspace and 16 by coordinate
   exchange (the paper's Section 5.3 rule), within stroke and away from
   singularities.
3. A CMM measures four spheres on the platform with 0.01 mm noise per
   coordinate (the paper's CMM has 0.010 mm point repeatability); the pose
   comes from an SVD fit. 24 further random poses are measured for validation.
4. Calibration by L∞ and by least squares (physical model), validation on the
   24 poses, the paper's Table 7 indicators, a 95 % certificate, a report and
   the exports for a control stack.

Everything is seeded; no input files, no network. It runs on the front door
(:mod:`pincal.workflow`), as a user's script would; the folder appears whole
or not at all.
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from pincal.calibration import CALIBRATION_FOLDER, Calibration
from pincal.design import make_design, sample_feasible
from pincal.exceptions import PincalWarning
from pincal.io.atomic import atomic_write
from pincal.io.folders import FolderKind, folder_being_written, json_object
from pincal.io.tables import write_table
from pincal.mechanisms import mechanism_of
from pincal.provenance import provenance
from pincal.units import from_si
from pincal.workflow import (
    calibrate,
    certify,
    load_geometry,
    perturb,
    validate,
    write_certificate,
    write_measurements,
)

__all__ = ["run_demo", "DEMO_FILES"]

DEMO_FILES = ("nominal.yaml", "actual.yaml", "poses.csv", "measurements.csv",
              "validation_measurements.csv", "demo.json", "report.html")
#: The demo's record (its summary).
DEMO_MARKER = "demo.json"
#: The files of the demo's export/ folder.
EXPORT_FILES = {"urdf": "calibrated.urdf", "control": "control.json",
                "ros2": "ros2_params.yaml", "python": "hexapod_ik.py", "c_header": "hexapod_ik.h"}
#: What the demo writes (and ``pincal report``, ``certify``, ``validate -o`` may add into
#: its calibration folders): ``--force`` replaces a folder holding only these.
DEMO_FOLDER = FolderKind(
    "demo folder",
    records=((DEMO_MARKER, json_object(lambda d: "runs" in d and "seed" in d)),),
    files=(*DEMO_FILES, "scene.html"),
    folders=(("linf", CALIBRATION_FOLDER), ("ls", CALIBRATION_FOLDER),
             ("export", FolderKind("demo export folder",
                                   files=(*EXPORT_FILES.values(), "calibrated.closures.yaml"))),
             *CALIBRATION_FOLDER.folders))


def run_demo(out_dir: str | Path = "pincal-demo", *, seed: int = 0, noise_mm: float = 0.01,
             force: bool = False, report: bool = True, echo: Any = print) -> dict[str, Any]:
    """Run the demo into ``out_dir``; return a summary dict (also written to demo.json)."""
    out = Path(out_dir)
    with folder_being_written(out, force=force, kind=DEMO_FOLDER) as tmp:
        summary = _run(tmp, out, seed=seed, noise_mm=noise_mm, report=report)
    _print_summary(summary, out, echo)
    return summary


def _run(out: Path, final: Path, *, seed: int, noise_mm: float, report: bool) -> dict[str, Any]:
    """The demo written into ``out`` (a temporary folder that becomes ``final``)."""
    from pincal.mechanisms.hexapod.error_tables import load_error_set
    from pincal.provenance import sha256_file

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    nominal = load_geometry("seed-hexapod")
    actual = perturb(nominal, errors="table2")
    truth = load_error_set("table2").physical_delta(nominal)
    mech = mechanism_of(nominal)
    space = mech.design_space(nominal)
    corners = make_design(space, "factorial", 16, rng, "d").poses
    ce = make_design(space, "coordinate-exchange", 16, rng, "d").poses
    fit_poses = np.vstack([corners, ce])
    val_poses = sample_feasible(space, 24, rng)
    cmm = mech.instrument("points", nominal, sigma=noise_mm * 1e-3)
    fit_ids = tuple(f"M{k + 1:02d}" for k in range(len(fit_poses)))
    val_ids = tuple(f"V{k + 1:02d}" for k in range(len(val_poses)))
    fit = mech.simulate(nominal, actual, fit_poses, cmm, rng, ids=fit_ids,
                        source=str(final / "measurements.csv"))
    check = mech.simulate(nominal, actual, val_poses, cmm, rng, ids=val_ids,
                          source=str(final / "validation_measurements.csv"))

    mech.write_robot(out / "nominal.yaml", nominal, header="Nominal geometry (paper Table 1)")
    mech.write_robot(out / "actual.yaml", actual,
                     header="The simulated robot's true geometry: nominal + paper Table 2 errors")
    cols = [("id", list(fit_ids))]
    cols += [(f"{c}_mm", from_si(fit_poses[:, k], "mm")) for k, c in enumerate("xyz")]
    cols += [(f"{c}_deg", from_si(fit_poses[:, 3 + k], "deg"))
             for k, c in enumerate(("roll", "pitch", "yaw"))]
    write_table(out / "poses.csv", cols, force=True,
                comments=("measurement poses: 16 factorial corners + 16 coordinate exchange",))
    note = (f"simulated CMM: 4 spheres, noise {noise_mm} mm per coordinate, seed {seed}; "
            "robot commanded with the nominal geometry, true geometry = actual.yaml",)
    write_measurements(out / "measurements.csv", fit, nominal, force=True, comments=note)
    write_measurements(out / "validation_measurements.csv", check, nominal, force=True,
                       comments=note)

    summary: dict[str, Any] = {"seed": seed, "noise_mm": noise_mm, "runs": {}}
    validations = {}
    notes: list[str] = []
    for method in ("linf", "ls"):
        prov = provenance({"measurements": {"path": str(final / "measurements.csv"),
                                            "sha256": sha256_file(out / "measurements.csv")}},
                          command="demo",
                          geometry_spec="seed-hexapod", method=method, model="physical",
                          seed=seed, noise_mm=noise_mm)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", PincalWarning)
            cal = calibrate(nominal, fit, method=method, provenance=prov)
        # Shown as notes: the demo's data are the paper's design on purpose (8 of the
        # coordinate-exchange poses coincide with factorial corners).
        notes += [str(w.message) for w in caught if issubclass(w.category, PincalWarning)
                  and str(w.message) not in notes]
        v = validate(cal, check)
        cal.write(out / method, validation=v, header=f"Calibrated by pincal demo ({method})")
        validations[method] = v
        delta = np.array([p.value for p in cal.parameters])
        summary["runs"][method] = {
            "iterations": cal.iterations, "solver": cal.solver, "rank": cal.rank,
            "parameter_rms_error_mm": float(np.sqrt(np.mean((delta - truth) ** 2)) * 1e3),
            "validation": v.to_dict()["after"], "fit": cal.after.to_dict()}
        # The accuracy the calibration can promise anywhere in the workspace (statistical:
        # the CMM noise is Gaussian, so there is no hard bound for a guaranteed certificate).
        cert = certify(cal, instrument="points", confidence=0.95, samples=200, map_resolution=9)
        write_certificate(cert, out / method, force=True)
        st = cert.statistical
        summary["runs"][method]["certificate_95"] = {
            "position_mm": None if st.groups["position"].unbounded
            else st.groups["position"].bound * 1e3,
            "orientation_deg": None if st.groups["orientation"].unbounded
            else float(np.degrees(st.groups["orientation"].bound)),
        }
    summary["validation_before"] = validations["linf"].to_dict()["before"]
    summary["notes"] = [n.replace(str(final / "measurements.csv") + ": ", "measurements.csv: ")
                        for n in notes]
    summary["_indicators"] = {"before": validations["linf"].before,
                              "linf": validations["linf"].after, "ls": validations["ls"].after}

    # Hand-off to a control stack, from the L∞ calibration folder (as a user would).
    exp = out / "export"
    exp.mkdir()
    Calibration.read(out / "linf").export(
        force=True, **{what: exp / name for what, name in EXPORT_FILES.items()})

    if report:
        from pincal.report.html import build_report

        build_report(out, title="pincal demo: the paper's robot, Table 2 errors, simulated CMM",
                     scene_poses=fit_poses)
    summary["elapsed_s"] = time.perf_counter() - t0
    atomic_write(out / DEMO_MARKER, json.dumps(
        {k: v for k, v in summary.items() if not k.startswith("_")}, indent=2) + "\n")
    return summary


def _print_summary(summary: dict[str, Any], out: Path, echo: Any) -> None:
    ind = summary.pop("_indicators")
    echo("pincal demo: the paper's hexapod with its Table 2 errors, 32 measured poses "
         f"(CMM noise {summary['noise_mm']} mm), validated at 24 other poses")
    echo(f"{'':24s} {'before':>21s} {'after L-infinity':>21s} {'after least squares':>21s}")
    echo(f"{'':24s} {'pos [mm]':>10s} {'ori [deg]':>10s} {'pos [mm]':>10s} {'ori [deg]':>10s} "
         f"{'pos [mm]':>10s} {'ori [deg]':>10s}")
    for key, label in (("max", "Maximum error"), ("range", "Range of error"),
                       ("mean", "Average error"), ("rms", "Root-mean-square error")):
        vals = []
        for i in (ind["before"], ind["linf"], ind["ls"]):
            vals += [getattr(i, f"position_{key}") * 1e3,
                     np.degrees(getattr(i, f"orientation_{key}"))]
        echo(f"{label:24s} " + " ".join(f"{v:10.4f}" if i % 2 == 0 else f"{v:10.5f}"
                                        for i, v in enumerate(vals)))
    from pincal.validation import RANGE_DEFINITION

    echo(f"({RANGE_DEFINITION})")
    for m in ("linf", "ls"):
        r = summary["runs"][m]
        echo(f"{m}: {r['iterations']} iterations ({r['solver']}), rank {r['rank']}/42, parameter "
             f"RMS error vs the true robot {r['parameter_rms_error_mm']:.4f} mm")
        c = r["certificate_95"]
        if c["position_mm"] is not None:
            echo(f"      certified (95 %, simultaneous over the whole workspace): position error "
                 f"<= {c['position_mm']:.4f} mm, orientation <= {c['orientation_deg']:.5f} deg")
    for note in summary.get("notes", []):
        echo("note (the demo keeps the paper's design: 16 factorial corners + 16 coordinate-"
             f"exchange poses, some of which land on the same corners): {note}")
    echo(f"wrote {out}/ (report.html, linf/, ls/, export/, measurements) in "
         f"{summary['elapsed_s']:.1f} s")
