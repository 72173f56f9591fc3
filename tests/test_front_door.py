"""The front door: ``import pincal`` is light and complete, the README's Python runs, the
notebooks use only public names, the command line imports only what it shows, records
round-trip, warnings name the user's line."""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import pincal
from pincal.calibration import Calibration

ROOT = Path(__file__).resolve().parent.parent
#: Public modules below the front door that notebooks and studies may import from.
PUBLIC_MODULES = ("pincal.study", "pincal.report.plots", "pincal.design", "pincal.certificate")


def _python(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, cwd=ROOT).stdout


def test_import_pincal_imports_no_numerics():
    out = _python("import sys, pincal; print(sorted(m for m in sys.modules "
                  "if m.split('.')[0] in ('numpy', 'scipy', 'pinocchio', 'yaml', 'matplotlib')"
                  " or m.startswith('pincal.')))")
    assert out.strip() == "['pincal.exceptions']"


def test_every_public_name_is_there_with_a_docstring():
    missing = [n for n in pincal.__all__ if n != "__version__" and not
               (getattr(pincal, n).__doc__ or "").strip()]
    assert not missing
    for name in ("load_geometry", "read_measurements", "calibrate", "Calibration", "validate",
                 "certify", "plan", "simulate", "perturb"):
        assert name in pincal.__all__ and name in dir(pincal)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        pincal.nope  # noqa: B018


@pytest.mark.slow
def test_the_readme_python_example_runs(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## Python\n"):]
    block = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    exec(compile(block, "README.md (Python)", "exec"), {})  # noqa: S102 - our own README
    assert (tmp_path / "cal-linf" / "calibration.json").is_file()
    assert (tmp_path / "calibrated.urdf").is_file() and (tmp_path / "calibrated.closures.yaml").is_file()


def _notebook_imports(path: Path) -> list[tuple[str, str | None]]:
    nb = json.loads(path.read_text(encoding="utf-8"))
    out: list[tuple[str, str | None]] = []
    for cell in nb["cells"]:
        if cell["cell_type"] != "code":
            continue
        tree = ast.parse("".join(cell["source"]))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                out += [(a.name, None) for a in node.names if a.name.startswith("pincal")]
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("pincal"):
                out += [(node.module, a.name) for a in node.names]
            elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id == "pincal":
                out.append(("pincal", node.attr))
    return out


@pytest.mark.parametrize("path", sorted((ROOT / "notebooks").glob("*.ipynb")),
                         ids=lambda p: p.stem)
def test_notebooks_use_only_public_names(path):
    import importlib

    bad = []
    for module, name in _notebook_imports(path):
        if module == "pincal":
            if name is not None and name not in pincal.__all__:
                bad.append(f"pincal.{name}")
            continue
        if module not in PUBLIC_MODULES:
            bad.append(module)
            continue
        public = getattr(importlib.import_module(module), "__all__", ())
        if name is not None and (name.startswith("_") or name not in public):
            bad.append(f"{module}.{name}")
    assert not bad, f"{path.name} uses non-public names: {bad}"


def test_cli_help_imports_only_the_command_list():
    code = ("import sys\nfrom pincal.cli import main\ntry:\n    main({argv})\nexcept SystemExit:\n"
            "    pass\nprint(sorted(m for m in sys.modules if m.startswith('pincal.cli.') or "
            "m.split('.')[0] in ('numpy', 'scipy', 'pinocchio')))")
    assert _python(code.format(argv="['--help']")).strip().splitlines()[-1] == "[]"
    # A command's help imports that command's module and not the numerics behind it.
    loaded = _python(code.format(argv="['calibrate', '--help']")).strip().splitlines()[-1]
    assert "pincal.cli.calibrate" in loaded and "pincal.cli.certify" not in loaded
    assert "scipy" not in loaded and "pinocchio" not in loaded


def test_each_command_registers_the_help_line_the_list_shows():
    from pincal.cli import COMMANDS, build_parser

    parser = build_parser(full=True)
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    shown = {a.dest: a.help for a in sub._choices_actions}
    assert shown == COMMANDS


def test_a_warning_names_the_users_line(seed_geometry):
    m = pincal.simulate(seed_geometry, seed_geometry,
                        np.tile(seed_geometry.home_pose, (12, 1)), instrument="pose")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pincal.calibrate(seed_geometry, m, method="ls")  # every pose at home: warnings
    mine = [w for w in caught if issubclass(w.category, pincal.PincalWarning)]
    assert mine and all(w.filename == __file__ for w in mine), [w.filename for w in mine]


# ---------------------------------------------------------------------- records
@pytest.fixture(scope="module")
def small_calibration():
    robot = pincal.load_geometry("seed-hexapod")
    actual = pincal.perturb(robot, errors="table4")
    poses = pincal.plan(robot, 20, design="random", seed=3).poses
    meas = pincal.simulate(robot, actual, poses, instrument="pose", noise=1e-6, seed=4)
    return robot, actual, meas, pincal.calibrate(robot, meas, method="ls")


def test_a_calibration_reads_back_as_the_same_object(small_calibration, tmp_path):
    robot, _, meas, cal = small_calibration
    folder = cal.write(tmp_path / "cal")
    assert sorted(p.name for p in folder.iterdir()) == ["calibrated.yaml", "calibration.json",
                                                        "nominal.yaml"]
    for path in (folder, folder / "calibration.json", folder / "calibrated.yaml",
                 folder / "nominal.yaml"):
        back = Calibration.read(path)
        assert back == cal
    back = Calibration.read(folder)
    assert back.parameter("a3_x").value == cal.parameter("a3_x").value
    np.testing.assert_array_equal(back.residuals_after, cal.residuals_after)
    np.testing.assert_array_equal(back.measurements.readings, meas.readings)
    assert back.identifiability.identifiable == cal.identifiability.identifiable
    assert back.calibrated.equals(cal.calibrated, atol=0.0)  # exact, not 15 digits
    assert repr(back).startswith("Calibration(hexapod 'seed-hexapod', physical/ls, 20 poses")


def test_the_calibration_folder_appears_whole_and_is_replaced_only_with_force(
        small_calibration, tmp_path):
    _, _, _, cal = small_calibration
    folder = cal.write(tmp_path / "cal")
    (folder / "certificate.json").write_text("{}")  # stale output of an earlier run
    with pytest.raises(pincal.UsageError, match="--force"):
        cal.write(folder)
    cal.write(folder, force=True)
    assert not (folder / "certificate.json").exists()  # nothing stale survives a re-run
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries
    mine = tmp_path / "my-data"
    mine.mkdir()
    (mine / "notes.txt").write_text("precious")
    with pytest.raises(pincal.UsageError, match="not a pincal result"):
        cal.write(mine, force=True)
    assert (mine / "notes.txt").read_text() == "precious"


def test_an_edited_calibrated_yaml_is_refused_not_guessed(small_calibration, tmp_path):
    _, _, _, cal = small_calibration
    folder = cal.write(tmp_path / "cal")
    text = (folder / "calibrated.yaml").read_text()
    (folder / "calibrated.yaml").write_text(text.replace("3091.2", "3092.2", 1))
    with pytest.raises(pincal.InputError, match="differs from calibration.json"):
        Calibration.read(folder / "calibrated.yaml")
    assert Calibration.read(folder) == cal  # the folder itself is the record


def test_a_plain_geometry_is_not_a_calibration(tmp_path):
    from pincal.mechanisms.hexapod.geometry_file import write_geometry

    write_geometry(tmp_path / "g.yaml", pincal.load_geometry("seed-hexapod"))
    with pytest.raises(pincal.InputError, match="not a calibration folder"):
        Calibration.read(tmp_path / "g.yaml")
    with pytest.raises(pincal.InputError, match="calibration not found"):
        Calibration.read(tmp_path / "nowhere")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "calibration.json").write_text('{"schema": "pincal.calibration/9"}')
    with pytest.raises(pincal.InputError, match="another pincal version"):
        Calibration.read(tmp_path / "broken")
    (tmp_path / "broken" / "calibration.json").write_text('{"schema": "pincal.calibration/1"}')
    with pytest.raises(pincal.InputError, match="not a complete calibration record"):
        Calibration.read(tmp_path / "broken")


def test_validation_and_certificate_records_round_trip(small_calibration, tmp_path):
    from pincal.validation import ValidationResult

    robot, actual, _, cal = small_calibration
    check = pincal.simulate(robot, actual, pincal.plan(robot, 8, design="random", seed=9).poses,
                            instrument="pose", seed=5)
    v = pincal.validate(cal, check)
    back = ValidationResult.read(v.write(tmp_path / "validation.json"))
    np.testing.assert_array_equal(back.errors_after, v.errors_after)
    assert back.after == v.after and "maximum" in str(back)
    cert = pincal.certify(cal, confidence=0.95, samples=20, map_resolution=3)
    folder = cal.write(tmp_path / "cal")
    written = pincal.write_certificate(cert, folder)
    assert written[-1].name == "certificate.json"  # the record last, after its maps
    again = pincal.read_certificate(folder)
    for group in ("position", "orientation"):
        assert again.statistical.bound(group) == pytest.approx(cert.statistical.bound(group),
                                                               rel=1e-12)
    assert again.maps_png == cert.maps_png and again.options["samples"] == 20
    with pytest.raises(pincal.UsageError, match="pointwise bounds need the certificate"):
        again.statistical.pointwise(robot.home_pose)


def test_the_identification_problem_file_round_trips(small_calibration, tmp_path):
    from pincal.identify.problem import build_problem, row_weights
    from pincal.io.problem_file import load_problem, save_problem

    rng = np.random.default_rng(0)
    prob = build_problem(rng.normal(size=(5, 6)), rng.normal(size=(5, 6, 3)),
                         weights=row_weights(1.4), parameter_names=["a", "b", "c"],
                         parameter_units=["m", "m", "rad"])
    back = load_problem(save_problem(tmp_path / "p.npz", prob))
    np.testing.assert_array_equal(back.A, prob.A)
    assert back.parameter_names == prob.parameter_names and back.parameter_units == ["m", "m", "rad"]
    (tmp_path / "x.npz").write_bytes(b"not numpy")
    with pytest.raises(pincal.InputError, match="cannot read the problem file"):
        load_problem(tmp_path / "x.npz")


def test_commands_accept_the_folder_and_its_files_alike(small_calibration, tmp_path, run_cli):
    robot, actual, _, cal = small_calibration
    folder = cal.write(tmp_path / "cal")
    check = pincal.simulate(robot, actual, pincal.plan(robot, 6, design="random", seed=2).poses,
                            instrument="pose", seed=8)
    pincal.write_measurements(tmp_path / "check.csv", check, robot)
    outputs = []
    for arg in (folder, folder / "calibration.json", folder / "calibrated.yaml"):
        code, out, err = run_cli("validate", arg, tmp_path / "check.csv", "--json")
        assert code == 0, err
        outputs.append(json.loads(out)["after"])
        code, out, err = run_cli("export", arg, "--control", tmp_path / f"c{len(outputs)}.json")
        assert code == 0, err
    assert outputs[0] == outputs[1] == outputs[2]
    assert len({(tmp_path / f"c{k}.json").read_text() for k in (1, 2, 3)}) == 1


def test_pincal_help_lists_every_command(run_cli):
    from pincal.cli import COMMANDS

    code, out, _ = run_cli("--help")
    assert code == 0 and all(name in out for name in COMMANDS)
    assert os.environ.get("PINCAL_DEBUG") != "1"
