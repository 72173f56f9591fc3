"""The geometry file: ``schema: pincal.hexapod/1`` YAML with explicit units.

Example (the shipped preset ``seed-hexapod``, paper Table 1)::

    schema: pincal.hexapod/1
    name: seed-hexapod
    units: {length: mm, angle: deg}     # or m / rad (um, mrad also accepted)
    platform_joints: [[1394.7, 122.0, 0.0], ...]   # a_i, 6 rows, platform frame
    base_joints: [[2049.3, 3038.5, 0.0], ...]      # b_i, 6 rows, base frame
    home_pose: [0, 0, 3091.2, 0, 0, 0]             # x, y, z, roll, pitch, yaw
    leg_offsets: [...]     # optional: l0_i, reading s_i = |leg_i| - l0_i (eq. 5)
    stroke: [-900, 900]    # optional actuator reading limits
    workspace:             # optional, relative to the home pose
      x: [-300, 300]
      ...

Lengths are in ``units.length``, angles in ``units.angle``; pincal converts to
SI on reading and back on writing. Every error names the key that is wrong.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from pincal.exceptions import InputError, MissingFileError
from pincal.io.atomic import atomic_write, check_writable
from pincal.io.yaml_safe import dump_yaml, load_yaml_file
from pincal.mechanisms.hexapod.geometry import POSE_NAMES, HexapodGeometry, home_leg_lengths
from pincal.units import LENGTH_UNITS, angle_factor, from_si, length_factor, to_si

__all__ = [
    "SCHEMA",
    "load_geometry",
    "geometry_from_dict",
    "geometry_to_dict",
    "write_geometry",
    "preset_names",
    "preset_path",
]

SCHEMA = "pincal.hexapod/1"
_REQUIRED = ("schema", "name", "units", "platform_joints", "base_joints", "home_pose")
_OPTIONAL = ("leg_offsets", "stroke", "workspace", "actuators", "measurement_frames", "description",
             "calibration")
#: instrument_T_base: the base frame in the instrument's frame; output_T_target: the
#: measured target in the platform (output) frame.
_FRAME_KEYS = ("instrument_T_base", "output_T_target")
_LEGACY_TARGET_KEY = "platform_T_target"
_POSE_KIND = ("length",) * 3 + ("angle",) * 3


def preset_names() -> list[str]:
    """Names of the geometries shipped with pincal."""
    folder = resources.files("pincal.presets")
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def preset_path(name: str) -> Path:
    """Path of a shipped geometry by name."""
    p = resources.files("pincal.presets") / f"{name}.yaml"
    if not p.is_file():
        raise InputError(
            f"no geometry file or preset named {name!r}; presets: {', '.join(preset_names())}"
        )
    return Path(str(p))


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{where}: expected a number, got {value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise InputError(f"{where}: expected a finite number, got {value!r}")
    return v


def _vector(value: Any, n: int, where: str) -> list[float]:
    if not isinstance(value, (list, tuple)):
        raise InputError(f"{where}: expected a list of {n} numbers, got {value!r}")
    if len(value) != n:
        raise InputError(f"{where}: expected {n} numbers, got {len(value)}")
    return [_number(v, f"{where}[{i}]") for i, v in enumerate(value)]


def _rows(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, (list, tuple)):
        raise InputError(f"{where}: expected 6 rows of [x, y, z], got {value!r}")
    if len(value) != 6:
        raise InputError(f"{where}: expected 6 rows (one per leg), got {len(value)}")
    return np.array([_vector(r, 3, f"{where} row {i + 1}") for i, r in enumerate(value)])


def geometry_from_dict(data: Any, *, source: str = "<geometry>") -> HexapodGeometry:
    """Validate a parsed geometry file and convert it to SI."""
    try:
        return _geometry_from_dict(data)
    except InputError as err:
        if err.source is None:
            raise InputError(err.detail, source=source) from None
        raise


def _geometry_from_dict(data: Any) -> HexapodGeometry:
    if not isinstance(data, Mapping):
        raise InputError(f"expected a YAML mapping with keys {', '.join(_REQUIRED)}")
    unknown = [k for k in data if k not in _REQUIRED + _OPTIONAL]
    if unknown:
        raise InputError(
            f"unknown key(s) {', '.join(map(repr, unknown))}; valid keys: "
            f"{', '.join(_REQUIRED + _OPTIONAL)}"
        )
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise InputError(f"missing key(s) {', '.join(missing)}")
    if data["schema"] != SCHEMA:
        raise InputError(f"schema: expected {SCHEMA!r}, got {data['schema']!r}")
    name = data["name"]
    if not isinstance(name, str) or not name.strip():
        raise InputError(f"name: expected a non-empty string, got {name!r}")
    if len(name) > 200 or any(not ch.isprintable() for ch in name):
        raise InputError("name: expected at most 200 printable characters (no control characters "
                         "or line breaks)")
    units = data["units"]
    if not isinstance(units, Mapping) or set(units) != {"length", "angle"}:
        raise InputError(f"units: expected {{length: mm|m|um, angle: deg|rad|mrad}}, got {units!r}")
    lu, au = units["length"], units["angle"]
    length_factor(lu, where="units.length")
    angle_factor(au, where="units.angle")
    pose_units = [lu] * 3 + [au] * 3

    def pose_si(values: list[float]) -> np.ndarray:
        return np.array([to_si(v, u) for v, u in zip(values, pose_units)])

    a = to_si(_rows(data["platform_joints"], "platform_joints"), lu)
    b = to_si(_rows(data["base_joints"], "base_joints"), lu)
    home = pose_si(_vector(data["home_pose"], 6, "home_pose"))
    if data.get("leg_offsets") is not None:
        raw_l0 = _vector(data["leg_offsets"], 6, "leg_offsets")
        l0 = to_si(np.array(raw_l0), lu)
        if np.any(l0 <= 0):
            raise InputError(f"leg_offsets: leg lengths must be positive, got {raw_l0}")
    else:
        l0 = home_leg_lengths(a, b, home)
    reading_unit, gains = lu, None
    act = data.get("actuators")
    if act is not None:
        reading_unit, gains = _actuators(act, lu)
    reads_length = reading_unit in LENGTH_UNITS
    stroke = None
    if data.get("stroke") is not None:
        st = _vector(data["stroke"], 2, "stroke")
        if not st[0] < st[1]:
            raise InputError(f"stroke: expected [s_min, s_max] with s_min < s_max, got {st}")
        # The stroke is in the readings' unit: the length unit, or the actuators' own unit.
        stroke = (to_si(st[0], lu), to_si(st[1], lu)) if reads_length else (st[0], st[1])
    frames: dict[str, np.ndarray] = {}
    mf = data.get("measurement_frames")
    if mf is not None:
        if isinstance(mf, Mapping) and _LEGACY_TARGET_KEY in mf:
            # Files of pincal <= 0.1 named the target frame platform_T_target.
            if "output_T_target" in mf:
                raise InputError("measurement_frames: give output_T_target once (it was called "
                                 "platform_T_target before; keep one of them)")
            mf = {("output_T_target" if k == _LEGACY_TARGET_KEY else k): v for k, v in mf.items()}
        if not isinstance(mf, Mapping) or any(k not in _FRAME_KEYS for k in mf):
            raise InputError("measurement_frames: expected a mapping with keys "
                             f"{', '.join(_FRAME_KEYS)} (poses [x, y, z, roll, pitch, yaw])")
        for k in _FRAME_KEYS:
            if mf.get(k) is not None:
                frames[k] = pose_si(_vector(mf[k], 6, f"measurement_frames.{k}"))
    workspace = None
    if data.get("workspace") is not None:
        ws = data["workspace"]
        if not isinstance(ws, Mapping):
            raise InputError("workspace: expected a mapping {x: [lo, hi], ..., yaw: [lo, hi]}")
        extra = [k for k in ws if k not in POSE_NAMES]
        if extra:
            raise InputError(
                f"workspace: unknown coordinate(s) {', '.join(map(repr, extra))}; "
                f"valid: {', '.join(POSE_NAMES)}"
            )
        missing = [k for k in POSE_NAMES if k not in ws]
        if missing:
            raise InputError(f"workspace: missing coordinate(s) {', '.join(missing)}")
        workspace = np.zeros((6, 2))
        for i, k in enumerate(POSE_NAMES):
            lo, hi = _vector(ws[k], 2, f"workspace.{k}")
            if not lo <= hi:
                raise InputError(f"workspace.{k}: lower limit {lo} above upper limit {hi}")
            workspace[i] = (to_si(lo, pose_units[i]), to_si(hi, pose_units[i]))
    metadata: dict[str, Any] = {}
    for key in ("description", "calibration"):
        if data.get(key) is not None:
            metadata[key] = data[key]
    if "description" in metadata and not isinstance(metadata["description"], str):
        raise InputError("description: expected a string")
    if "calibration" in metadata and not isinstance(metadata["calibration"], Mapping):
        raise InputError("calibration: expected a mapping of metadata")
    metadata["units"] = {"length": units["length"], "angle": units["angle"]}
    return HexapodGeometry(
        name=name,
        a_platform=a,
        b_base=b,
        home_pose=home,
        leg_offsets=l0,
        stroke=stroke,
        workspace=workspace,
        metadata=metadata,
        reading_unit=reading_unit if not reads_length else "m",
        gains=gains,
        instrument_T_base=frames.get("instrument_T_base"),
        output_T_target=frames.get("output_T_target"),
    )


_READING_UNIT = __import__("re").compile(r"^[a-z][a-z0-9]{0,15}$")


def _actuators(act: Any, lu: str) -> tuple[str, np.ndarray | None]:
    """``actuators: {reading_unit, gains}`` -> (unit, gains [m per reading unit] or None)."""
    if not isinstance(act, Mapping) or any(k not in ("reading_unit", "gains") for k in act):
        raise InputError("actuators: expected {reading_unit: rev|count|mm|..., gains: [k1, ..., k6]}")
    unit = act.get("reading_unit", lu)
    if not isinstance(unit, str) or not _READING_UNIT.match(unit):
        raise InputError(f"actuators.reading_unit: expected a short lower-case unit name such as "
                         f"rev, count or mm, got {unit!r}")
    raw = act.get("gains")
    if unit in LENGTH_UNITS:
        # Length readings: the gain is a dimensionless scale (mm per mm).
        gains = None if raw is None else np.array(_vector(raw, 6, "actuators.gains"))
    else:
        if raw is None:
            raise InputError(f"actuators.gains: required when readings are in {unit!r}: give the "
                             f"leg length change per {unit} in {lu}, one per leg")
        gains = to_si(np.array(_vector(raw, 6, "actuators.gains")), lu)  # m per reading unit
    if gains is not None and np.any(gains == 0):
        raise InputError("actuators.gains: a gain of zero makes a leg unactuated")
    return unit, gains


def load_geometry(spec: str | os.PathLike[str]) -> HexapodGeometry:
    """Load a geometry from a file path or a preset name (``seed-hexapod``)."""
    p = Path(spec)
    if not p.exists():
        if p.suffix or os.sep in str(spec):
            if str(spec) in preset_names():
                p = preset_path(str(spec))
            else:
                raise MissingFileError(
                    f"geometry file not found; presets: {', '.join(preset_names())}",
                    source=str(spec),
                )
        else:
            p = preset_path(str(spec))
    data = load_yaml_file(p)
    geometry = geometry_from_dict(data, source=str(p))
    from pincal.mechanisms.hexapod.input_checks import validate_geometry

    # A calibrated geometry's home is a reference pose: if the real robot (as calibrated)
    # needs a reading just outside the stroke there, that is worth a warning, not a refusal.
    calibrated = "calibration" in geometry.metadata
    validate_geometry(geometry, source=str(p), home_in_stroke="warn" if calibrated else "error")
    return geometry


def _round(v: float) -> float:
    # Unit conversion adds noise in the last bits (1394.7 mm -> 1.3947 m -> 1394.7000000000003 mm);
    # 15 significant digits hide that and still round-trip to well below 1e-12 m.
    return float(f"{v:.15g}")


def geometry_to_dict(
    geometry: HexapodGeometry,
    *,
    units: tuple[str, str] | None = None,
    extra: Mapping[str, Any] | None = None,
    precise: bool = False,
) -> dict[str, Any]:
    """The file representation of ``geometry`` in ``units = (length, angle)``.

    The default units are those the geometry was read in (or mm, deg). Numbers are
    rounded to 15 significant digits (unit conversion noise hidden) unless
    ``precise``: then they are the exact doubles (records).
    """
    rnd = (lambda v: float(v)) if precise else _round  # noqa: E731
    if units is None:
        u = geometry.metadata.get("units") or {"length": "mm", "angle": "deg"}
        units = (u["length"], u["angle"])
    lu, au = units
    length_factor(lu)
    angle_factor(au)
    pose_units = [lu] * 3 + [au] * 3

    def L(v: float) -> float:
        return rnd(from_si(float(v), lu))

    def P(v: float, i: int) -> float:
        return rnd(from_si(float(v), pose_units[i]))
    out: dict[str, Any] = {
        "schema": SCHEMA,
        "name": geometry.name,
        "units": {"length": lu, "angle": au},
    }
    if "description" in geometry.metadata:
        out["description"] = geometry.metadata["description"]
    out["platform_joints"] = [[L(v) for v in row] for row in geometry.a_platform]
    out["base_joints"] = [[L(v) for v in row] for row in geometry.b_base]
    out["home_pose"] = [P(v, i) for i, v in enumerate(geometry.home_pose)]
    out["leg_offsets"] = [L(v) for v in geometry.leg_offsets]
    if not geometry.readings_are_lengths or geometry.gains is not None:
        act: dict[str, Any] = {"reading_unit": lu if geometry.readings_are_lengths
                               else geometry.reading_unit}
        if geometry.gains is not None:
            act["gains"] = ([rnd(float(v)) for v in geometry.gains] if geometry.readings_are_lengths
                            else [L(v) for v in geometry.gains])
        out["actuators"] = act
    if geometry.stroke is not None:
        if geometry.readings_are_lengths:
            out["stroke"] = [L(geometry.stroke[0]), L(geometry.stroke[1])]
        else:
            out["stroke"] = [rnd(geometry.stroke[0]), rnd(geometry.stroke[1])]
    if geometry.workspace is not None:
        out["workspace"] = {
            k: [P(geometry.workspace[i, 0], i), P(geometry.workspace[i, 1], i)]
            for i, k in enumerate(POSE_NAMES)
        }
    frames = {k: [P(v, i) for i, v in enumerate(getattr(geometry, k))]
              for k in _FRAME_KEYS if getattr(geometry, k) is not None}
    if frames:
        out["measurement_frames"] = frames
    if "calibration" in geometry.metadata:
        out["calibration"] = geometry.metadata["calibration"]
    if extra:
        out.update(extra)
    return out


def write_geometry(
    path: str | os.PathLike[str],
    geometry: HexapodGeometry,
    *,
    units: tuple[str, str] | None = None,
    force: bool = True,
    header: str | None = None,
) -> Path:
    """Write ``geometry`` as a ``pincal.hexapod/1`` file, atomically."""
    target = check_writable(path, force=force)
    text = dump_yaml(geometry_to_dict(geometry, units=units))
    if header:
        text = "".join(f"# {ln}\n" for ln in header.splitlines()) + text
    atomic_write(target, text)
    return target
