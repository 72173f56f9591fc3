"""``pincal study``: the paper's simulation study (Sections 5.1-5.2, Table 7)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from pincal.choices import NOISE_DISTRIBUTIONS, STUDY_EVALUATIONS, STUDY_POSE_DESIGNS
from pincal.cli.common import geometry_arg
from pincal.exceptions import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "study",
        help="reproduce the paper's simulation study (Figures 4-10, Table 7)",
        description=(
            "Monte-Carlo study of Section 5.2: error sets I-III (Tables 3-5), instrument noise, "
            "pose sets 1-4 (32 random, 24 factorial, 32 and 64 coordinate exchange), L-infinity "
            "vs least squares, physical vs seed60 models; plus the Section 5.1 model "
            "verification and Table 7's indicators. Writes study.csv (tidy, one row per run), "
            "summary.csv, table7.md, verification.csv and PNG figures to DIR. Runs in parallel "
            "on all cores; results do not depend on the number of workers."
        ),
    )
    p.add_argument("geometry", nargs="?", default="seed-hexapod", metavar="GEOMETRY",
                   help="nominal geometry (default seed-hexapod)")
    p.add_argument("-o", "--output", default="pincal-study", metavar="DIR")
    p.add_argument("--repeats", type=int, default=5, help="Monte-Carlo repeats per cell (default 5)")
    p.add_argument("--noise-mm", metavar="S,S,...", help="noise levels [mm] (default 0.0001,0.001,0.01,0.1)")
    p.add_argument("--error-sets", metavar="T,T,...", help="error tables (default table3,table4,table5)")
    p.add_argument("--random-errors", action="store_true",
                   help="draw a fresh error set of each table's sigma per repeat")
    p.add_argument("--noise-distribution", choices=NOISE_DISTRIBUTIONS, default="gaussian",
                   help="instrument noise: gaussian (default) or uniform (bounded) of the same sigma")
    p.add_argument("--instrument", choices=("points", "pose"), default="points",
                   help="points: CMM feature points fitted by SVD (the paper's, default); pose: a "
                        "6-D tracker whose every pose component carries its own noise")
    p.add_argument("--evaluate", choices=STUDY_EVALUATIONS, default="robot",
                   help="how 'after' is evaluated in summary.csv, the figures and Table 7: robot = "
                        "the true robot commanded through the calibrated geometry (default); "
                        "paper = the linear error model with the identified parameters, as the "
                        "paper's Section 5.2 (before J dp_true, after J (dp_true - dp)); linear = "
                        "the true robot commanded at the pose corrected by the linear model "
                        "(study.csv always holds all three)")
    p.add_argument("--poses", choices=STUDY_POSE_DESIGNS, default="pincal", dest="pose_design",
                   help="pose sets 1-4 and Table 7's poses: pincal = D-optimal for the physical "
                        "model (default); paper = the paper's rule (condition number of its "
                        "60-parameter error Jacobian; Table 7: factorial + coordinate exchange, "
                        "24 evenly distributed verification poses)")
    p.add_argument("--explain", action="store_true",
                   help="run the explanation experiment instead of the grid: win rates of "
                        "L-infinity over least squares on the maximum error, per model "
                        "(physical, seed60) x evaluation (robot, paper, linear) x instrument "
                        "(points, pose) x noise distribution x noise (0.001, 0.1 mm), --trials "
                        "random robots each (error set II's sigma, pose set 3)")
    p.add_argument("--trials", type=int, default=30,
                   help="random robots per cell of --explain (default 30)")
    p.add_argument("--quick", action="store_true", help="a small grid (smoke test)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the cases on an existing Dask cluster (dask.distributed), e.g. "
                        "tcp://10.0.0.5:8786 (pip install 'pincal[cluster]'; every worker needs "
                        "the same pincal); results equal the local pool's for the same seed")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--force", action="store_true",
                   help="replace DIR if it holds a previous study (DIR is written whole: a "
                        "temporary folder beside it, renamed when every file is in it)")
    p.set_defaults(func=run)


def _floats(text: str | None, what: str) -> tuple[float, ...] | None:
    import math

    if text is None:
        return None
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if not vals or any(not (v >= 0 and math.isfinite(v)) for v in vals):
        raise UsageError(f"{what} {text!r}: expected comma-separated non-negative numbers")
    return vals


def config_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~pincal.study.StudyConfig` of the command line's options."""
    from pincal.mechanisms.hexapod.error_tables import load_error_set
    from pincal.study import DEFAULT_POSE_SETS, StudyConfig

    cfg = StudyConfig(repeats=args.repeats, seed=args.seed, random_errors=args.random_errors)
    if args.quick:
        cfg = StudyConfig(error_sets=("table4",), noise_mm=(0.001, 0.1),
                          pose_sets=(DEFAULT_POSE_SETS[0], DEFAULT_POSE_SETS[2]), repeats=2,
                          n_eval=50, seed=args.seed, random_errors=args.random_errors)
    cfg.noise_distribution = args.noise_distribution
    cfg.instrument = args.instrument
    cfg.evaluate = args.evaluate
    cfg.pose_design = args.pose_design
    noise = _floats(args.noise_mm, "--noise-mm")
    if noise:
        cfg.noise_mm = noise
    if args.error_sets:
        cfg.error_sets = tuple(s.strip() for s in args.error_sets.split(",") if s.strip())
        for s in cfg.error_sets:
            load_error_set(s)  # validates the name early
    if cfg.repeats < 1:
        raise UsageError("--repeats must be at least 1")
    if args.trials < 1:
        raise UsageError("--trials must be at least 1")
    return cfg


def run(args: argparse.Namespace) -> int:
    from pincal.io.folders import check_folder_target, folder_being_written
    from pincal.study import run_study, summarise

    cfg = config_from_args(args)
    nominal = geometry_arg(args.geometry)
    target = Path(args.output)
    if args.explain:
        return _explain(args, nominal, target)
    check_folder_target(target, force=args.force, kind=study_folder())  # before the work
    t0 = time.perf_counter()
    rows = _run(nominal, cfg, args, run_study)
    t_study = time.perf_counter() - t0
    with folder_being_written(target, force=args.force, kind=study_folder()) as out:
        figs, md, found, label = _write(out, nominal, cfg, rows, summarise, t_study, args)
    print(f"pincal study: {cfg.n_cases()} cases, {len(rows)} calibrations in {t_study:.1f} s "
          f"(after evaluated: {label}; pose sets: {cfg.pose_design})")
    for line in found:
        print("  " + line)
    print(md)
    print(f"wrote {target}/study.csv, summary.csv, table7.md, verification.csv, study.json and "
          f"{len(figs)} figures")
    return 0


#: The record file that marks a folder as a pincal study (``--force`` replaces only such).
STUDY_MARKER = "study.json"
STUDY_FILES = ("study.csv", "summary.csv", "table7.md", "verification.csv", "fig*.png")


def _made_by(command: str) -> Any:
    """A test of a record without a schema: its provenance names pincal and ``command``."""
    def test(d: Any) -> bool:
        prov = d["provenance"]
        return isinstance(prov["pincal_version"], str) and prov["options"]["command"] == command
    return test


def study_folder() -> Any:
    """What the study writes (:class:`~pincal.io.folders.FolderKind`): ``--force``
    replaces a folder holding only these."""
    from pincal.io.folders import FolderKind, json_object

    return FolderKind("study folder", records=((STUDY_MARKER, json_object(_made_by("study"))),),
                      files=STUDY_FILES)


def explain_folder() -> Any:
    """What ``study --explain`` writes (a :class:`~pincal.io.folders.FolderKind`)."""
    from pincal.io.folders import FolderKind, json_object

    return FolderKind("study --explain folder",
                      records=((EXPLAIN_MARKER, json_object(_made_by("study --explain"))),),
                      files=EXPLAIN_FILES)


def _run(nominal: Any, cfg: Any, args: argparse.Namespace, run_study: Any) -> Any:
    """The study's rows: on the local process pool, or on the Dask cluster at --scheduler."""
    progress = not args.no_progress
    if not args.scheduler:
        return run_study(nominal, cfg, workers=args.workers, progress=progress)
    from pincal.study import dask_executor

    with dask_executor(args.scheduler) as executor:
        return run_study(nominal, cfg, executor=executor, progress=progress)


def _write(out: Path, nominal: Any, cfg: Any, rows: Any, summarise: Any, t_study: float,
           args: argparse.Namespace) -> tuple[list, str, list[str], str]:
    import numpy as np

    from pincal.io.atomic import atomic_write
    from pincal.io.tables import write_table
    from pincal.mechanisms.hexapod.error_tables import load_error_set
    from pincal.provenance import provenance
    from pincal.report.plots import (
        plot_identification_by_pose_set,
        plot_reduction_vs_noise,
        plot_verification,
    )
    from pincal.study import (
        findings,
        markdown_table7,
        model_verification,
        table7,
        verification_path,
    )

    cols = list(rows[0].keys())
    write_table(out / "study.csv", [(c, [r[c] for r in rows]) for c in cols], force=True)
    summary = summarise(rows)
    write_table(out / "summary.csv", [(c, [r[c] for r in summary]) for c in summary[0]], force=True)

    # Section 5.1 verification with Table 2 errors.
    path = verification_path(nominal)
    ver = model_verification(nominal, load_error_set("table2"), path)
    vcols = [("pose", [str(k + 1) for k in range(len(path))])]
    for name, arr in ver.items():
        vcols += [(f"{name}_{c}_mm", arr[:, k] * 1e3) for k, c in enumerate("xyz")]
        vcols += [(f"{name}_w{c}_deg", np.degrees(arr[:, 3 + k])) for k, c in enumerate("xyz")]
    write_table(out / "verification.csv", vcols, force=True)
    figs = list(plot_verification(ver["true"], {"physical": ver["physical"], "seed60": ver["seed60"]},
                                  out / "fig4_verification_position.png",
                                  out / "fig5_verification_orientation.png"))
    for es in sorted({r["error_set"] for r in rows}):
        figs.append(plot_identification_by_pose_set(rows, es, out / f"fig6-8_identification_set_{es}.png"))
    ps = "3" if any(r["pose_set"] == "3" for r in rows) else rows[0]["pose_set"]
    from pincal.study import EVALUATIONS

    label = f"{cfg.evaluate} ({EVALUATIONS[cfg.evaluate]})"
    for model in sorted({r["model"] for r in rows}, key=lambda m: m != "physical"):
        suffix = "" if model == "physical" else f"_{model}"
        figs.append(plot_reduction_vs_noise(rows, "pos_reduction_pct",
                                            "max position error reduction [%]",
                                            out / f"fig9_position_vs_noise{suffix}.png", pose_set=ps,
                                            model=model, evaluation=label))
        figs.append(plot_reduction_vs_noise(rows, "rot_reduction_pct",
                                            "max orientation error reduction [%]",
                                            out / f"fig10_orientation_vs_noise{suffix}.png",
                                            pose_set=ps, model=model, evaluation=label))

    design = ("the paper's rule (condition number of its error Jacobian), 24 evenly distributed "
              "verification poses" if cfg.pose_design == "paper" else
              "pincal's D-optimal designs, 24 random verification poses")
    md = ("# Table 7 (simulated): absolute pose errors at 24 verification poses\n\n"
          "Robot with the paper's Table 2 errors, 32 fit poses (factorial + coordinate exchange: "
          f"{design}), CMM point noise 0.01 mm. After: {label}.\n")
    for model in cfg.models:
        t7 = table7(nominal, load_error_set("table2"), seed=args.seed, model=model,
                    evaluate=cfg.evaluate, pose_design=cfg.pose_design)
        md += f"\n## {model} model\n\n" + markdown_table7(t7) + "\n"
    atomic_write(out / "table7.md", md)
    found = findings(summary)
    meta = {"config": cfg.to_dict(), "cases": cfg.n_cases(), "runs": len(rows),
            "wall_time_s": t_study, "findings": found,
            "scheduler": args.scheduler or "local process pool",
            "provenance": provenance({}, command="study", seed=args.seed),
            "figures": [str(f.name) for f in figs]}
    atomic_write(out / STUDY_MARKER, json.dumps(meta, indent=2) + "\n")
    return figs, md, found, label


def _explain(args: argparse.Namespace, nominal: Any, target: Path) -> int:
    """``--explain``: the win-rate experiment (pincal.study.explanation_study), written
    whole to ``target`` like the study (its record: ``explanation.json``)."""
    from pincal.io.folders import check_folder_target, folder_being_written
    from pincal.study import explanation_study, table7_trials

    check_folder_target(target, force=args.force, kind=explain_folder())  # before the work
    kw: dict[str, Any] = {"trials": args.trials}
    if args.quick:
        kw = {"trials": min(args.trials, 4), "noise_mm": (0.001,), "instruments": ("points",),
              "n_eval": 50}
    t0 = time.perf_counter()
    rows = explanation_study(nominal, seed=args.seed, workers=args.workers,
                             progress=not args.no_progress, **kw)
    elapsed = time.perf_counter() - t0
    t7 = table7_trials(nominal, trials=kw["trials"], seed=args.seed)
    with folder_being_written(target, force=args.force, kind=explain_folder()) as out:
        md = _write_explanation(out, rows, t7, kw, elapsed, args)
    print(f"pincal study --explain: {len(rows)} calibrations in {elapsed:.1f} s")
    print(md)
    print(f"wrote {target}/explanation.csv, win_rates.csv, explanation.md, explanation.json")
    return 0


#: The record file of ``pincal study --explain``'s folder.
EXPLAIN_MARKER = "explanation.json"
EXPLAIN_FILES = ("explanation.csv", "win_rates.csv", "explanation.md")


def _write_explanation(out: Path, rows: Any, t7: Any, kw: dict[str, Any], elapsed: float,
                       args: argparse.Namespace) -> str:
    """Write the explanation experiment's files into ``out``; returns explanation.md."""
    from pincal.io.atomic import atomic_write
    from pincal.io.tables import write_table
    from pincal.provenance import provenance
    from pincal.study import (
        explanation_statements,
        markdown_table7_trials,
        markdown_win_rates,
        model_error_statements,
        win_rates,
    )

    cols = list(rows[0].keys())
    write_table(out / "explanation.csv", [(c, [r[c] for r in rows]) for c in cols], force=True)
    cells = win_rates(rows) + win_rates(rows, metric="rot")
    keys = sorted({k for c in cells for k in c}, key=lambda k: list(cells[0]).index(k)
                  if k in cells[0] else 99)
    write_table(out / "win_rates.csv", [(k, [c.get(k, float("nan")) for c in cells])
                                        for k in keys], force=True)
    pos = [c for c in cells if c["metric"] == "pos"]
    rot = [c for c in cells if c["metric"] == "rot"]
    statements = explanation_statements(pos) + model_error_statements(rows)
    md = ("# Why the paper finds that L-infinity gives fewer pose errors\n\n"
          f"L-infinity wins (smaller maximum position error component at {kw.get('n_eval', 100)} "
          "evaluation poses than least squares), out of the trials of each cell:\n\n"
          + markdown_win_rates(pos) + "\n\nOrientation:\n\n" + markdown_win_rates(rot)
          + "\n\n" + "\n".join(f"* {s}" for s in statements)
          + f"\n\n## Table 7's experiment over {kw['trials']} noise draws\n\n"
            "The paper's Table 2 robot, 32 fit poses (factorial + coordinate exchange), CMM "
            "noise 0.01 mm, 24 verification poses; the paper reports max position reductions "
            "of 86.48 % (L∞) and 84.22 % (LS), max orientation 87.85 % and 85.14 %.\n\n"
          + markdown_table7_trials(t7) + "\n")
    atomic_write(out / "explanation.md", md)
    meta = {"trials": kw["trials"], "rows": len(rows), "wall_time_s": elapsed,
            "statements": statements, "table7_trials": t7,
            "provenance": provenance({}, command="study --explain", seed=args.seed)}
    atomic_write(out / EXPLAIN_MARKER, json.dumps(meta, indent=2) + "\n")
    return md
