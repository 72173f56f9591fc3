"""The calibration report: one self-contained HTML page (plus its PNGs).

``build_report(DIR)`` reads every calibration result under ``DIR`` -- ``DIR``
itself or its sub-folders holding a ``calibration.json`` written by ``pincal
calibrate`` (and optionally a ``validation.json`` written by ``pincal
validate``) -- and writes ``DIR/report.html`` and ``DIR/figures/*.png``:
summary and Table 7 indicators, per-pose error bars before/after (the
paper's Figures 13-14), error histograms, fit vs validation residuals, the
singular-value spectrum and identifiable set, the identified parameters with
units, warnings, provenance, and an embedded 3-D view of the robot (meshcat,
generated offline -- no network listener). Figures are embedded as data URIs
and the 3-D view as an ``iframe srcdoc``, so the page opens anywhere without
a server. Every string that comes from a file (robot, parameter and pose
names, paths) is HTML-escaped.
"""

from __future__ import annotations

import base64
import html
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from pincal import __version__
from pincal.exceptions import InputError
from pincal.io.atomic import atomic_write

__all__ = ["find_runs", "build_report"]

_CSS = """
body{font-family:-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:0;color:#1d2330;background:#f6f7f9}
header{background:#1f3a5f;color:#fff;padding:14px 24px;height:52px}
header h1{margin:0;font-size:21px} header p{margin:4px 0 0;font-size:13px;opacity:.85}
main{padding:8px 24px 40px} section{background:#fff;border:1px solid #dde1e7;border-radius:6px;
margin:14px 0;padding:12px 18px} h2{font-size:17px;margin:4px 0 10px}
table{border-collapse:collapse;font-size:13px;margin:6px 0} td,th{border:1px solid #dde1e7;
padding:3px 8px;text-align:right} th{background:#eef1f5} td.l,th.l{text-align:left}
img{max-width:100%;border:1px solid #eee;margin:6px 0} .warn{color:#a33;font-weight:600}
iframe.scene{width:100%;height:460px;border:1px solid #ccd;border-radius:4px;background:#ddd}
details{margin:6px 0} code{font-size:12px}
"""


def find_runs(result_dir: str | os.PathLike[str]) -> list[Path]:
    """Calibration folders under ``result_dir`` (itself included): those with a record."""
    from pincal.calibration import RECORD_FILE

    d = Path(result_dir)
    if not d.exists():
        from pincal.exceptions import MissingFileError

        raise MissingFileError("not found: expected a calibration folder (pincal calibrate -o "
                               "DIR) or a folder of them", source=str(d))
    if not d.is_dir():
        raise InputError("not a folder", source=str(d))
    runs = [d] if (d / RECORD_FILE).is_file() else []
    runs += sorted(p.parent for p in d.glob(f"*/{RECORD_FILE}"))
    if not runs:
        raise InputError(f"no {RECORD_FILE} here or in its sub-folders: run `pincal calibrate -o "
                         "DIR` first", source=str(d))
    return runs


def _parameters_for_display(cal: Any) -> list[dict[str, Any]]:
    """Identified parameters in mm / deg (other units as they are)."""
    from pincal.units import from_si

    out = []
    for p in cal.parameters:
        unit = {"m": "mm", "rad": "deg"}.get(p.unit, p.unit)
        value = float(from_si(p.value, unit)) if unit != p.unit else float(p.value)
        out.append({"name": p.name, "value": value, "unit": unit,
                    "identifiable": p.identifiable, "description": p.description})
    return out


def _run_data(run: Path) -> dict[str, Any]:
    """What the report shows of one calibration folder, read through the records."""
    from pincal.calibration import VALIDATION_FILE, Calibration
    from pincal.validation import ValidationResult
    from pincal.workflow import CERTIFICATE_FILE, read_certificate

    cal = Calibration.read(run)
    val = ValidationResult.read(run / VALIDATION_FILE) if (run / VALIDATION_FILE).is_file() \
        else None
    cert = read_certificate(run / CERTIFICATE_FILE) if (run / CERTIFICATE_FILE).is_file() \
        else None
    return {
        "calibration": cal,
        "model": cal.model, "method": cal.method, "solver": cal.solver,
        "iterations": cal.iterations, "rank": cal.rank, "n_parameters": len(cal.parameters),
        "condition_number": cal.condition_number,
        "fit": {"before": cal.before.to_dict(), "after": cal.after.to_dict()},
        "identifiability": cal.identifiability.to_dict(),
        "parameters": _parameters_for_display(cal),
        "warnings": list(cal.warnings), "notes": dict(cal.notes),
        "provenance": dict(cal.provenance),
        "certificate": None if cert is None else {**cert.summary, "maps_png": cert.maps_png},
        "validation": None if val is None else val.to_dict(),
    }


def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{_e(alt)}" src="data:image/png;base64,{data}">'


def _norms(rows: list[list[float]]) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(rows, dtype=float).reshape(-1, 6)
    return np.linalg.norm(a[:, :3], axis=1), np.linalg.norm(a[:, 3:], axis=1)


def _table(headers: list[str], rows: list[list[Any]], left: int = 1) -> str:
    h = "".join(f'<th class="{"l" if i < left else ""}">{_e(c)}</th>' for i, c in enumerate(headers))
    body = "".join(
        "<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{_e(c)}</td>' for i, c in enumerate(r))
        + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def _fmt(v: Any, digits: int = 4) -> str:
    try:
        return f"{float(v):.{digits}f}"
    except (TypeError, ValueError):
        return str(v)


def _certificate_html(cert: dict | None, run_dir: Path) -> str:
    """The accuracy certificate of a run (``pincal certify``), if there is one."""
    if not cert:
        return ""
    rows = []
    for kind, label in (("guaranteed", "guaranteed (bounded instrument error)"),
                        ("statistical", "statistical (simultaneous, Gaussian noise)")):
        c = cert.get(kind)
        if not c:
            continue
        cells = [label, c.get("status", "?")]
        for group in ("position", "orientation"):
            g = c.get(group)
            if not g:
                cells.append("-")
            elif g.get("unbounded"):
                cells.append("UNBOUNDED")
            else:
                cells.append(f"{g['bound']:.6g} {g.get('unit', '')}")
        if kind == "guaranteed":
            cells.append(f"instrument bound {c.get('instrument_bound')} {c.get('instrument_bound_unit', '')}")
        else:
            cells.append(f"{100 * c.get('confidence', 0):g} % confidence, sigma "
                         f"{c.get('sigma', float('nan')):.4g} {c.get('sigma_unit', '')}, k = "
                         f"{c.get('scheffe_factor_k', float('nan')):.3f}")
        rows.append(cells)
        if c.get("message"):
            rows.append(["", c["message"], "", "", ""])
    imgs = "".join(_img(run_dir / name, name) for name in cert.get("maps_png", [])
                   if (run_dir / name).is_file())
    return ("<h3>Accuracy certificate over the whole workspace</h3>"
            + _table(["certificate", "status", "position bound", "orientation bound", "assumes"], rows,
                     left=2)
            + imgs)


def build_report(result_dir: str | os.PathLike[str], *, title: str | None = None,
                 scene: bool = True, scene_poses: np.ndarray | None = None) -> Path:
    """Write ``DIR/report.html`` and ``DIR/figures/*.png``; return the HTML path."""
    from pincal.report.plots import (
        _plt,
        outside_legend,
        plot_error_bars,
        plot_histograms,
        plot_singular_values,
        save_figure,
    )

    out = Path(result_dir)
    runs = find_runs(out)
    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    data = []
    for r in runs:
        rep = _run_data(r)
        label = r.name if r != out else f"{rep['model']}-{rep['method']}"
        data.append((r, label, rep, rep["validation"]))

    parts: list[str] = []
    first_geom = data[0][2]["calibration"].calibrated
    robot = first_geom.name if first_geom is not None else "robot"
    title = title or f"pincal calibration report: {robot}"

    # ---------------------------------------------------------------- 3-D view
    if scene and first_geom is not None and getattr(first_geom, "mechanism", "") != "hexapod":
        parts.append("<section><h2>3-D view</h2><p>The 3-D view draws the hexapod only so far "
                     f"(this robot is a {_e(str(first_geom.mechanism))} robot).</p></section>")
    elif scene and first_geom is not None:
        from pincal.report.scene import robot_scene_html

        page = robot_scene_html(first_geom, scene_poses)
        atomic_write(out / "scene.html", page)
        parts.append('<section><h2>3-D view (calibrated geometry'
                     + (", animated through the measurement poses" if scene_poses is not None else "")
                     + ')</h2><iframe class="scene" title="3-D view" srcdoc="' + _e(page)
                     + '"></iframe><p>Drag to rotate, scroll to zoom. Also in <code>scene.html</code>.</p>'
                       '</section>')

    # ---------------------------------------------------------------- summary
    rows = []
    for _, label, rep, val in data:
        fb, fa = rep["fit"]["before"], rep["fit"]["after"]
        row = [label, rep["model"], rep["method"], rep["solver"], rep["iterations"],
               f"{rep['rank']}/{rep['n_parameters']}", _fmt(rep["condition_number"], 1),
               _fmt(fb["position"]["maximum"]), _fmt(fa["position"]["maximum"]),
               _fmt(fb["orientation"]["maximum"], 5), _fmt(fa["orientation"]["maximum"], 5)]
        if val:
            row += [_fmt(val["before"]["position"]["maximum"]), _fmt(val["after"]["position"]["maximum"]),
                    _fmt(val["before"]["orientation"]["maximum"], 5),
                    _fmt(val["after"]["orientation"]["maximum"], 5)]
        else:
            row += ["-"] * 4
        rows.append(row)
    parts.append("<section><h2>Summary</h2>" + _table(
        ["run", "model", "method", "solver", "iterations", "rank", "condition",
         "fit max pos before [mm]", "fit max pos after [mm]", "fit max ori before [deg]",
         "fit max ori after [deg]", "validation max pos before [mm]", "validation max pos after [mm]",
         "validation max ori before [deg]", "validation max ori after [deg]"], rows, left=4) + "</section>")

    # ---------------------------------------------------------------- Table 7
    vals = [(label, val) for _, label, _, val in data if val]
    if vals:
        head = ["indicator", "before pos [mm]", "before ori [deg]"]
        for label, _ in vals:
            head += [f"{label} pos [mm]", f"{label} ori [deg]"]
        t7 = []
        for key, name in (("maximum", "Maximum error"), ("range", "Range of error"),
                          ("average", "Average error"), ("rms", "Root-mean-square error")):
            row = [name, _fmt(vals[0][1]["before"]["position"][key]),
                   _fmt(vals[0][1]["before"]["orientation"][key])]
            for _, v in vals:
                row += [_fmt(v["after"]["position"][key]), _fmt(v["after"]["orientation"][key])]
            t7.append(row)
        n = vals[0][1]["n_poses"]
        from pincal.validation import RANGE_DEFINITION

        parts.append(f"<section><h2>Validation indicators at {n} poses not used in the fit "
                     "(paper Table 7 layout)</h2>" + _table(head, t7)
                     + f"<p>{_e(RANGE_DEFINITION[0].upper() + RANGE_DEFINITION[1:])}.</p>"
                     + "</section>")

        # Figures 13-14
        ids = [p["id"] for p in vals[0][1]["per_pose"]]
        pb, rb = _norms(vals[0][1]["residuals_si"]["before"])
        after_p, after_r = {}, {}
        for label, v in vals:
            pa, ra = _norms(v["residuals_si"]["after"])
            after_p[label], after_r[label] = pa * 1e3, np.degrees(ra)
        f13 = plot_error_bars(ids, pb * 1e3, after_p, "mm", "Absolute position errors at validation "
                              "poses (paper Figure 13)", figdir / "fig13_position_per_pose.png")
        f14 = plot_error_bars(ids, np.degrees(rb), after_r, "deg", "Absolute orientation errors at "
                              "validation poses (paper Figure 14)", figdir / "fig14_orientation_per_pose.png")
        hist_b = plot_histograms({"before": pb * 1e3}, "mm", "Validation position errors before",
                                 figdir / "hist_validation_position_before.png")
        hist_a = plot_histograms(after_p, "mm", "Validation position errors after",
                                 figdir / "hist_validation_position_after.png")
        hist_r = plot_histograms(after_r, "deg", "Validation orientation errors after",
                                 figdir / "hist_validation_orientation_after.png")
        parts.append("<section><h2>Per-pose errors before and after</h2>" + _img(f13, "Figure 13")
                     + _img(f14, "Figure 14") + _img(hist_b, "histogram before")
                     + _img(hist_a, "histogram after") + _img(hist_r, "histogram orientation")
                     + "</section>")

    # ---------------------------------------------------------------- fit vs validation
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
    labels = [label for _, label, _, _ in data]
    for ax, kind, unit in ((axes[0], "position", "mm"), (axes[1], "orientation", "deg")):
        fit_max = [rep["fit"]["after"][kind]["maximum"] for _, _, rep, _ in data]
        fit_rms = [rep["fit"]["after"][kind]["rms"] for _, _, rep, _ in data]
        val_max = [val["after"][kind]["maximum"] if val else np.nan for _, _, _, val in data]
        val_rms = [val["after"][kind]["rms"] if val else np.nan for _, _, _, val in data]
        x = np.arange(len(labels))
        for k, (vals_, name) in enumerate(((fit_max, "fit max"), (val_max, "validation max"),
                                           (fit_rms, "fit RMS"), (val_rms, "validation RMS"))):
            ax.bar(x + (k - 1.5) * 0.2, vals_, 0.2, label=name)
        ax.set_xticks(x, labels)
        ax.set_ylabel(f"{kind} error after [{unit}]")
        ax.grid(alpha=0.3, axis="y")
    outside_legend(fig)
    fv = save_figure(fig, figdir / "fit_vs_validation.png")
    parts.append("<section><h2>Fit vs validation residuals (after calibration)</h2>"
                 + _img(fv, "fit vs validation") + "</section>")

    # ---------------------------------------------------------------- per run details
    for run_dir, label, rep, _ in data:
        ident = rep["identifiability"]
        sv = np.asarray(ident["singular_values_scaled"], dtype=float)
        fsv = plot_singular_values(sv, int(ident["rank"]), figdir / f"singular_values_{label}.png")
        prm = [[p["name"], _fmt(p["value"], 6), p["unit"], "yes" if p["identifiable"] else "no (nominal)",
                p["description"]] for p in rep["parameters"]]
        rel = "".join(f"<li>{_e(t)}</li>" for t in ident.get("relation_texts", []))
        warn = "".join(f'<li class="warn">{_e(w)}</li>' for w in rep.get("warnings", []))
        notes = rep.get("notes", {})
        left = ""
        cal_rec = rep["calibration"]
        if not cal_rec.has_geometry:
            left = (f"<p class='warn'>No calibrated geometry (no calibrated.yaml): "
                    f"{_e(cal_rec.no_geometry_reason)}. The fit's 'after' is the "
                    f"{_e(cal_rec.after_model)}'s (the paper's evaluation, δΩ_m − J δp); the "
                    "identified parameters and the predicted pose errors are in "
                    "calibration.json. Validation, certificates and exports need a geometry.</p>")
        elif notes.get("left_out"):
            left = (f"<p class='warn'>Left out of calibrated.yaml: {_e(', '.join(notes['left_out']))}. "
                    f"{_e(notes.get('left_out_reason', ''))}</p>")
        prov = rep.get("provenance", {})
        cert_html = _certificate_html(rep.get("certificate"), run_dir)
        parts.append(
            f"<section><h2>Run {_e(label)}: {_e(rep['model'])} model, {_e(rep['method'])} fit</h2>"
            + (f"<ul>{warn}</ul>" if warn else "") + left
            + f"<p>Identifiable parameters: {ident['rank']} of {ident['n_parameters']}; condition number "
              f"{_fmt(ident['condition_number_identifiable'], 1)} (identifiable set).</p>"
            + _img(fsv, "singular values")
            + (f"<details><summary>{len(ident['dropped'])} unidentifiable parameters (kept at nominal) "
               f"and what absorbs them</summary><ul>{rel}</ul></details>" if ident["dropped"] else "")
            + cert_html
            + f"<details><summary>Identified parameters ({len(prm)})</summary>"
            + _table(["parameter", "value", "unit", "identifiable", "description"], prm) + "</details>"
            + f"<details><summary>Provenance</summary><pre>{_e(json.dumps(prov, indent=1))}</pre></details>"
            + "</section>")

    body = "\n".join(parts)
    page = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{_e(title)}</title>"
            f"<style>{_CSS}</style></head><body><header><h1>{_e(title)}</h1><p>pincal {_e(__version__)}"
            f" &middot; {len(data)} run(s) from {_e(out)}</p></header><main>{body}</main></body></html>\n")
    return atomic_write(out / "report.html", page)
