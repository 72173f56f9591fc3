"""The architecture's rules as tests (docs/architecture.md), read from the imports (AST).

1. Generic code knows no mechanism: ``model/``, ``error_models/``, ``identify/``
   and ``certificate/`` import nothing from ``mechanisms/``, ``cli/``, ``report/``
   or the front door (``calibration``, ``workflow``).
2. Files at the edges: those generic packages import nothing from ``io/`` and
   open no files (no ``open()``, ``read_text`` / ``write_text`` / ``read_bytes`` /
   ``write_bytes``, ``numpy.save*`` / ``load*`` / ``*txt``).
3. ``io/`` is generic: it imports no mechanism, error model, identification
   step, certificate, report, CLI or front door.
4. Nothing below the command line imports ``cli/``.
5. A mechanism imports no other mechanism: the generic URDF mechanism knows no hexapod
   (and the hexapod no URDF robot).

Each rule is checked on the installed package and, to show that the check
itself can fail, on a copy of the package with one forbidden module added.
"""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "pincal"

GENERIC = ("model", "error_models", "identify", "certificate")
GENERIC_MUST_NOT_IMPORT = ("pincal.mechanisms", "pincal.cli", "pincal.report", "pincal.io",
                           "pincal.calibration", "pincal.workflow")
IO_MUST_NOT_IMPORT = ("pincal.mechanisms", "pincal.error_models", "pincal.certificate",
                      "pincal.report", "pincal.cli", "pincal.calibration", "pincal.workflow",
                      "pincal.identify.calibrate", "pincal.identify.solvers")
FILE_CALLS = {"open", "read_text", "write_text", "read_bytes", "write_bytes", "savez",
              "savez_compressed", "savetxt", "loadtxt", "genfromtxt", "fromfile", "tofile"}


def _module_name(root: Path, path: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, absolute module) of every import in the file, relative ones resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = package.split(".")
                base = ".".join(pkg[: len(pkg) - node.level + 1] + ([base] if base else []))
            out.append((node.lineno, base))
            out += [(node.lineno, f"{base}.{a.name}") for a in node.names]
    return out


def _file_calls(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
            if name in FILE_CALLS or (name in ("load", "save") and isinstance(f, ast.Attribute)
                                      and isinstance(f.value, ast.Name) and f.value.id in ("np", "numpy")):
                out.append((node.lineno, name))
    return out


def _under(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def layering_violations(root: Path) -> list[str]:
    """Every broken rule in the package at ``root``, as ``file:line: what``."""
    out: list[str] = []
    for path in sorted(root.rglob("*.py")):
        module = _module_name(root, path)
        rel = path.relative_to(root.parent)
        sub = module.split(".")[1] if module.count(".") else ""
        generic = sub in GENERIC
        found: dict[tuple[int, str], str] = {}  # one message per line and rule
        for line, imp in _imports(path, module):
            if generic and _under(imp, GENERIC_MUST_NOT_IMPORT):
                found.setdefault((line, "generic"), f"generic module imports {imp}")
            if sub == "io" and _under(imp, IO_MUST_NOT_IMPORT):
                found.setdefault((line, "io"), f"io/ imports {imp}")
            if sub not in ("cli", "__main__") and _under(imp, ("pincal.cli",)):
                found.setdefault((line, "cli"), f"imports the command line ({imp})")
            if sub == "mechanisms" and module.count(".") >= 2:
                own = module.split(".")[2]
                other = [m for m in ("hexapod", "urdf") if m != own]
                if _under(imp, tuple(f"pincal.mechanisms.{m}" for m in other)):
                    found.setdefault((line, "mechanism"),
                                     f"mechanism {own} imports another mechanism ({imp})")
        out += [f"{rel}:{line}: {text}" for (line, _), text in found.items()]
        if generic:
            out += [f"{rel}:{line}: generic module opens files ({name}())"
                    for line, name in _file_calls(path)]
    return out


def test_the_package_keeps_its_layers():
    assert layering_violations(PACKAGE) == []


@pytest.mark.parametrize("where, text, expected", [
    ("model/bad.py", "from pincal.mechanisms.hexapod.geometry import HexapodGeometry\n",
     "generic module imports pincal.mechanisms"),
    ("identify/bad.py", "def f():\n    from pincal.io.atomic import atomic_write\n",
     "generic module imports pincal.io"),
    ("error_models/bad.py", "from ..report import html\n", "generic module imports pincal.report"),
    ("certificate/bad.py", "def f(p):\n    return open(p).read()\n", "opens files (open())"),
    ("identify/bad2.py", "import numpy as np\ndef f(p, a):\n    np.save(p, a)\n", "opens files (save())"),
    ("io/bad.py", "from pincal.mechanisms.hexapod import geometry\n", "io/ imports pincal.mechanisms"),
    ("report/bad.py", "import pincal.cli.common\n", "imports the command line"),
    ("mechanisms/urdf/bad.py", "from pincal.mechanisms.hexapod import geometry\n",
     "imports another mechanism"),
])
def test_a_forbidden_module_is_caught(tmp_path, where, text, expected):
    copy = tmp_path / "pincal"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__", "urdf"))
    (copy / where).parent.mkdir(parents=True, exist_ok=True)  # "urdf" folders are not copied
    (copy / where).write_text(text, encoding="utf-8")
    found = layering_violations(copy)
    assert len(found) == 1 and expected in found[0] and where.split("/")[-1] in found[0], found
