#!/usr/bin/env python3
"""The numbers behind the README's section on controllers that keep their nominal model.

    python tools/compensation_report.py            # about a minute on 2 cores

1. Residual error of the true robot commanded through the nominal controller with
   ``pincal.compensate``'s output, after a noise-free L-infinity calibration from 40 random
   poses, on the paper's robot with Table 2-5 errors and on random robots (sigma 1 mm), at
   20,000 random poses of the workspace box and its 64 corners; and the exported Python and
   C functions against pincal.
2. The correction grid's interpolation error for a few spacings: the reported bound, the
   largest error at 10,000 random poses, and the true robot's error when commanded from the
   interpolated table.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import pincal
from pincal.compensation import _grid_nodes, compensate, correction_grid
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.rotations import pose_error

ROBOTS = ("table2", "table3", "table4", "table5", "random-1", "random-2", "random-3")


def actual_of(nominal, which):
    if which.startswith("table"):
        return pincal.perturb(nominal, errors=which)
    return pincal.perturb(nominal, sigma=1e-3, seed=int(which.split("-")[1]))


def true_error(actual, controller, commands, desired):
    e = pose_error(forward_kinematics(actual, inverse_kinematics(controller, commands)).poses,
                   desired)
    return np.linalg.norm(e[:, :3], axis=1).max(), np.linalg.norm(e[:, 3:], axis=1).max()


def c_commands(header: Path, q: np.ndarray, tmp: Path) -> np.ndarray | None:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    main = tmp / "main.c"
    main.write_text(f'#include <stdio.h>\n#include "{header}"\nint main(void) {{ double p[6], c[6];\n'
                    '  while (fread(p, sizeof p, 1, stdin) == 1) { pincal_compensate(p, c);\n'
                    '    fwrite(c, sizeof c, 1, stdout); } return 0; }\n')
    subprocess.run([cc, "-std=c99", "-O2", str(main), "-o", str(tmp / "c"), "-lm"], check=True)
    out = subprocess.run([str(tmp / "c")], input=q.tobytes(), capture_output=True, check=True)
    return np.frombuffer(out.stdout).reshape(-1, 6)


def main() -> int:
    nominal = pincal.load_geometry("seed-hexapod")
    lim = nominal.workspace_absolute()
    rng = np.random.default_rng(2026)
    q = np.concatenate([_grid_nodes([lim[k] for k in range(6)]),
                        rng.uniform(lim[:, 0], lim[:, 1], size=(20_000, 6))])
    inner = lim.mean(axis=1)[:, None] + 0.97 * (lim - lim.mean(axis=1)[:, None])
    q_in = rng.uniform(inner[:, 0], inner[:, 1], size=(2000, 6))
    design = pincal.plan(nominal, 40, design="random", seed=11)
    print("| robot | uncompensated max error (mm, deg) | largest correction (mm, deg) | "
          "compensated max error (m, rad) | Python - pincal (m/rad) | C - pincal (m/rad) |")
    print("|---|---|---|---|---|---|")
    cals = {}
    for which in ROBOTS:
        actual = actual_of(nominal, which)
        meas = pincal.simulate(nominal, actual, design.poses, noise=0.0, seed=1)
        cal = pincal.calibrate(nominal, meas, method="linf")
        cals[which] = (actual, cal)
        res = compensate(cal, q, outside_workspace="allow")
        p0, r0 = true_error(actual, nominal, q, q)
        p1, r1 = true_error(actual, nominal, res.commands, q)
        with tempfile.TemporaryDirectory() as tmp:
            d = Path(tmp)
            cal.export(python=d / "m.py", c_header=d / "m.h")
            spec = importlib.util.spec_from_file_location("m", d / "m.py")
            mod = importlib.util.module_from_spec(spec)
            assert spec.loader is not None
            spec.loader.exec_module(mod)
            want = compensate(cal, q_in).commands
            py = np.array([mod.compensate(*p) for p in q_in[:500]])
            dpy = np.abs(py - want[:500]).max()
            c = c_commands(d / "m.h", q_in, d)
            dc = "-" if c is None else f"{np.abs(c - want).max():.1e}"
        print(f"| {which} | {p0 * 1e3:.3f}, {np.degrees(r0):.4f} | "
              f"{res.position_correction.max() * 1e3:.3f}, "
              f"{np.degrees(res.rotation_correction.max()):.4f} | {p1:.1e}, {r1:.1e} | "
              f"{dpy:.1e} | {dc} |")
    print(f"\n({len(q)} poses: 64 corners and 20,000 uniform in the workspace box; Python on "
          "500 and C on 2,000 poses inside 97 % of it)\n")

    actual, cal = cals["table2"]
    print("| grid nodes | spacing (mm, deg) | nodes | bound x, y, z (um) | measured x, y, z (um) "
          "| bound r, p, y (mdeg) | measured r, p, y (mdeg) | robot error (um, mdeg) | time (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    test = None
    for nodes in (2, 3, 5, 7, 9):
        t0 = time.perf_counter()
        g = correction_grid(cal, nodes, n_test=2000, seed=1)
        dt = time.perf_counter() - t0
        lo, hi = g.nodes.min(axis=0), g.nodes.max(axis=0)
        if test is None:
            test = np.random.default_rng(7).uniform(lo, hi, size=(10_000, 6))
        exact = compensate(cal, test, outside_workspace="allow").commands
        err = np.abs(g.commands(test) - exact).max(axis=0)
        assert np.all(err <= g.error_bound), (nodes, err, g.error_bound)
        pe, re = true_error(actual, nominal, g.commands(test), test)
        h = g.spacing
        print(f"| {nodes} | {h[0] * 1e3:.0f}, {h[2] * 1e3:.0f}, {np.degrees(h[3]):.2f}, "
              f"{np.degrees(h[5]):.2f} | {g.n_nodes} | "
              + ", ".join(f"{v * 1e6:.3g}" for v in g.error_bound[:3]) + " | "
              + ", ".join(f"{v * 1e6:.3g}" for v in err[:3]) + " | "
              + ", ".join(f"{np.degrees(v) * 1e3:.3g}" for v in g.error_bound[3:]) + " | "
              + ", ".join(f"{np.degrees(v) * 1e3:.3g}" for v in err[3:]) + f" | {pe * 1e6:.3g}, "
              f"{np.degrees(re) * 1e3:.3g} | {dt:.1f} |")
    print("\n(Table 2 robot, noise-free calibration; measured: the largest error at 10,000 "
          "random poses; robot error: the true robot commanded from the interpolated table)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
