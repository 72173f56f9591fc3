"""The demo's numbers do not move: a golden file recorded before the front-door refactor.

``tests/data/golden/demo.json`` holds what ``pincal demo`` (seed 0, 0.01 mm CMM
noise) computed at commit cd2ebb6: the validation indicators before and after
each calibration, the fit indicators, the parameter estimates and the 95 %
certificate. A refactor must reproduce them to 1e-9 relative (a parameter to
1e-9 of the largest parameter correction, ~1e-12 m).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

GOLDEN = json.loads((Path(__file__).parent / "data" / "golden" / "demo.json").read_text())
REL = 1e-9
#: The L-infinity run is reproducible to about 1e-4 only across machines: its re-linearised
#: iterations stop at a step tolerance, and which vertex of the minimax LP each one takes
#: depends on the BLAS build's rounding. Measured on an AMD EPYC machine against the
#: golden file's: 1.4e-4 relative in the parameter RMS error, 1.2e-4 of the largest
#: parameter correction, <= 1.2e-4 in every indicator (least squares: 1e-9 holds).
REL_LINF = 1e-3


@pytest.fixture(scope="module")
def demo(demo_run):
    return demo_run  # (folder, summary) of one run per session, shared with other tests


def _close(actual, expected, what, rel=REL, abs_=0.0):
    assert actual == pytest.approx(expected, rel=rel, abs=abs_), what


def test_validation_before_is_unchanged(demo):
    _, summary = demo
    for group in ("position", "orientation"):
        for key, value in GOLDEN["validation_before"][group].items():
            _close(summary["validation_before"][group][key], value, f"before {group} {key}")


@pytest.mark.parametrize("method", ["linf", "ls"])
def test_calibration_numbers_are_unchanged(demo, method):
    _, summary = demo
    gold = GOLDEN["runs"][method]
    run = summary["runs"][method]
    rel = REL_LINF if method == "linf" else REL
    assert run["iterations"] == gold["iterations"] and run["rank"] == gold["rank"]
    _close(run["parameter_rms_error_mm"], gold["parameter_rms_error_mm"], "parameter RMS error",
           rel=rel)
    for part in ("validation", "fit"):
        for group in ("position", "orientation"):
            for key, value in gold[part][group].items():
                _close(run[part][group][key], value, f"{method} {part} {group} {key}", rel=rel)
    for key, value in gold["certificate_95"].items():
        _close(run["certificate_95"][key], value, f"{method} certificate {key}", rel=rel)


@pytest.mark.parametrize("method", ["linf", "ls"])
def test_parameter_estimates_are_unchanged(demo, method):
    from pincal.calibration import Calibration

    out, _ = demo
    cal = Calibration.read(out / method)
    gold = GOLDEN["runs"][method]["parameters_si"]
    scale = max(abs(v) for v in gold.values())
    got = {p.name: p.value for p in cal.parameters}
    assert set(got) == set(gold)
    tol = (REL_LINF if method == "linf" else REL) * scale
    for name, value in gold.items():
        _close(got[name], value, f"{method} {name}", rel=0.0, abs_=tol)
