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
   24 poses, the paper's Table 7 indicators, a report and the exports for a
   control stack.

Everything is seeded; no input files, no network.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from pincal.design import _sample_feasible, make_design
from pincal.export import (
    export_c_header,
    export_control_json,
    export_python_module,
    export_ros2_params,
    export_urdf,
)
from pincal.instruments import PointsInstrument, default_targets
from pincal.io.atomic import atomic_write, check_writable
from pincal.io.measurement_file import write_measurements
from pincal.io.tables import write_table
from pincal.mechanisms.hexapod.calibration import calibrate_hexapod, write_calibration
from pincal.mechanisms.hexapod.design import hexapod_design_space
from pincal.mechanisms.hexapod.error_tables import load_error_set
from pincal.mechanisms.hexapod.geometry_file import load_geometry, write_geometry
from pincal.mechanisms.hexapod.simulate import simulate_measurements
from pincal.mechanisms.hexapod.validation import validate
from pincal.provenance import provenance
from pincal.units import from_si

__all__ = ["run_demo", "DEMO_FILES"]

DEMO_FILES = ("nominal.yaml", "actual.yaml", "poses.csv", "measurements.csv",
              "validation_measurements.csv", "demo.json", "report.html")


def run_demo(out_dir: str | Path = "pincal-demo", *, seed: int = 0, noise_mm: float = 0.01,
             force: bool = False, report: bool = True, echo: Any = print) -> dict[str, Any]:
    """Run the demo into ``out_dir``; return a summary dict (also written to demo.json)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        from pincal.exceptions import UsageError

        raise UsageError(f"-o {out}: exists and is not a folder")
    for name in DEMO_FILES:
        check_writable(out / name, force=force)
    for sub in ("linf", "ls"):
        for name in ("calibrated.yaml", "report.json"):
            check_writable(out / sub / name, force=force)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    nominal = load_geometry("seed-hexapod")
    errors = load_error_set("table2")
    actual = errors.actual(nominal)
    space = hexapod_design_space(nominal)
    corners = make_design(space, "factorial", 16, rng, "d").poses
    ce = make_design(space, "coordinate-exchange", 16, rng, "d").poses
    fit_poses = np.vstack([corners, ce])
    val_poses = _sample_feasible(space, 24, rng)
    inst = PointsInstrument(default_targets(nominal.characteristic_length()), noise_mm * 1e-3)
    fit_ids = tuple(f"M{k + 1:02d}" for k in range(len(fit_poses)))
    val_ids = tuple(f"V{k + 1:02d}" for k in range(len(val_poses)))
    sim = simulate_measurements(nominal, actual, fit_poses, inst, rng, ids=fit_ids)
    ver = simulate_measurements(nominal, actual, val_poses, inst, rng, ids=val_ids)

    write_geometry(out / "nominal.yaml", nominal, force=True, header="Nominal geometry (paper Table 1)")
    write_geometry(out / "actual.yaml", actual, force=True,
                   header="The simulated robot's true geometry: nominal + paper Table 2 errors")
    cols = [("id", list(fit_ids))]
    cols += [(f"{c}_mm", from_si(fit_poses[:, k], "mm")) for k, c in enumerate("xyz")]
    cols += [(f"{c}_deg", from_si(fit_poses[:, 3 + k], "deg")) for k, c in enumerate(("roll", "pitch", "yaw"))]
    write_table(out / "poses.csv", cols, force=True,
                comments=("measurement poses: 16 factorial corners + 16 coordinate exchange",))
    note = (f"simulated CMM: 4 spheres, noise {noise_mm} mm per coordinate, seed {seed}; "
            "robot commanded with the nominal geometry, true geometry = actual.yaml",)
    write_measurements(out / "measurements.csv", sim.measurements, force=True, comments=note)
    write_measurements(out / "validation_measurements.csv", ver.measurements, force=True, comments=note)

    summary: dict[str, Any] = {"seed": seed, "noise_mm": noise_mm, "runs": {}}
    results = {}
    for method in ("linf", "ls"):
        res = calibrate_hexapod(nominal, sim.measurements, method=method, nominal_spec="seed-hexapod")
        prov = provenance({"measurements": out / "measurements.csv"}, command="demo",
                          geometry_spec="seed-hexapod", method=method, model="physical", seed=seed,
                          noise_mm=noise_mm)
        write_calibration(res, out / method, nominal=nominal, provenance=prov, force=True,
                          header=f"Calibrated by pincal demo ({method})")
        v = validate(res.calibrated, nominal, ver.measurements)
        vd = v.to_dict()
        atomic_write(out / method / "validation.json", json.dumps(vd, indent=2) + "\n")
        results[method] = (res, v)
        true_err = np.sqrt(np.mean((res.delta - errors.physical_delta(nominal)) ** 2))
        summary["runs"][method] = {"iterations": res.iterations, "solver": res.solver,
                                   "rank": res.rank, "parameter_rms_error_mm": float(true_err * 1e3),
                                   "validation": vd["after"], "fit": res.to_dict()["fit"]["after"]}
    summary["validation_before"] = results["linf"][1].to_dict()["before"]

    # The accuracy each calibration can promise anywhere in the workspace (statistical:
    # the CMM noise is Gaussian, so there is no hard bound for a guaranteed certificate).
    from pincal.mechanisms.hexapod.certification import certify_folder

    for method in ("linf", "ls"):
        c = certify_folder(out / method, instrument="points", confidence=0.95, samples=200,
                           map_resolution=9, force=True)
        st = c.certificate.statistical
        summary["runs"][method]["certificate_95"] = {
            "position_mm": None if st.groups["position"].unbounded else st.groups["position"].bound * 1e3,
            "orientation_deg": None if st.groups["orientation"].unbounded
            else float(np.degrees(st.groups["orientation"].bound)),
        }

    # Hand-off to a control stack, from the L∞ calibration file (as a user would).
    cal = load_geometry(out / "linf" / "calibrated.yaml")
    exp = out / "export"
    exp.mkdir(exist_ok=True)
    export_urdf(cal, exp / "calibrated.urdf", force=True)
    export_control_json(cal, exp / "control.json", force=True)
    export_ros2_params(cal, exp / "ros2_params.yaml", force=True)
    export_python_module(cal, exp / "hexapod_ik.py", force=True)
    export_c_header(cal, exp / "hexapod_ik.h", force=True)

    if report:
        from pincal.report.html import build_report

        build_report(out, title="pincal demo: the paper's robot, Table 2 errors, simulated CMM",
                     scene_poses=fit_poses)
    summary["elapsed_s"] = time.perf_counter() - t0
    atomic_write(out / "demo.json", json.dumps(summary, indent=2) + "\n")

    b = results["linf"][1].before
    a_inf, a_ls = results["linf"][1].after, results["ls"][1].after
    echo("pincal demo: the paper's hexapod with its Table 2 errors, 32 measured poses "
         f"(CMM noise {noise_mm} mm), validated at 24 other poses")
    echo(f"{'':24s} {'before':>21s} {'after L-infinity':>21s} {'after least squares':>21s}")
    echo(f"{'':24s} {'pos [mm]':>10s} {'ori [deg]':>10s} {'pos [mm]':>10s} {'ori [deg]':>10s} "
         f"{'pos [mm]':>10s} {'ori [deg]':>10s}")
    for key, label in (("max", "Maximum error"), ("range", "Range of error"),
                       ("mean", "Average error"), ("rms", "Root-mean-square error")):
        vals = []
        for ind in (b, a_inf, a_ls):
            vals += [getattr(ind, f"position_{key}") * 1e3, np.degrees(getattr(ind, f"orientation_{key}"))]
        echo(f"{label:24s} " + " ".join(f"{v:10.4f}" if i % 2 == 0 else f"{v:10.5f}"
                                        for i, v in enumerate(vals)))
    for m in ("linf", "ls"):
        r = summary["runs"][m]
        echo(f"{m}: {r['iterations']} iterations ({r['solver']}), rank {r['rank']}/42, parameter RMS "
             f"error vs the true robot {r['parameter_rms_error_mm']:.4f} mm")
        c = r["certificate_95"]
        if c["position_mm"] is not None:
            echo(f"      certified (95 %, simultaneous over the whole workspace): position error "
                 f"<= {c['position_mm']:.4f} mm, orientation <= {c['orientation_deg']:.5f} deg")
    echo(f"wrote {out}/ (report.html, linf/, ls/, export/, measurements) in {summary['elapsed_s']:.1f} s")
    return summary
