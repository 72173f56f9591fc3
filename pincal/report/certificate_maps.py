"""Maps of the accuracy certificates over the workspace (PNG, Agg backend, atomic writes).

Each map is a plane through the worst pose of its group: ``x``-``y`` through the
pose where the position bound is largest, ``roll``-``pitch`` through the pose
where the orientation bound is largest; the other four coordinates stay at that
pose's values. Panels: guaranteed and statistical bounds, position and
orientation, in the report's units. Poses that cannot be commanded (stroke,
singularity margin) are blank.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np

from pincal.io.atomic import atomic_write

__all__ = ["plot_certificate_maps"]


def _plt():  # noqa: ANN202
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_certificate_maps(certificate: dict[str, Any], folder: str | os.PathLike[str],
                          prefix: str = "certificate_map") -> list[Path]:
    """Write one PNG per map plane found in ``certificate`` (its ``to_dict()``) into ``folder``."""
    plt = _plt()
    kinds = [k for k in ("guaranteed", "statistical")
             if certificate.get(k) and certificate[k].get("maps")]
    if not kinds:
        return []
    planes = list(certificate[kinds[0]]["maps"])
    out = []
    for plane in planes:
        fig, axes = plt.subplots(len(kinds), 2, figsize=(11.5, 4.6 * len(kinds)), squeeze=False,
                                 constrained_layout=True)
        for r, kind in enumerate(kinds):
            m = certificate[kind]["maps"].get(plane)
            if m is None:
                continue
            a, b = (np.asarray(v, dtype=float) for v in m["axis_values"])
            for c, (key, unit_key, label) in enumerate(
                    (("position_bound", "position_unit", "position"),
                     ("orientation_bound", "orientation_unit", "orientation"))):
                ax = axes[r][c]
                Z = np.array([[np.nan if v is None else v for v in row] for row in m[key]])
                im = ax.pcolormesh(a, b, Z, shading="nearest", cmap="viridis")
                fig.colorbar(im, ax=ax, label=f"{label} bound [{m[unit_key]}]")
                ax.set_xlabel(f"{m['axes'][0]} [{m['axis_units'][0]}]")
                ax.set_ylabel(f"{m['axes'][1]} [{m['axis_units'][1]}]")
                title = "guaranteed" if kind == "guaranteed" else \
                    f"statistical ({100 * certificate[kind]['confidence']:g} %)"
                ax.set_title(f"{title}: {label}", fontsize=10)
                # The pose the plane goes through (the group's worst pose).
                through = m.get("through_pose_display")
                if through is not None:
                    ax.plot(*through, marker="x", color="red", ms=9, mew=2)
        fig.suptitle(f"Accuracy certificate over the workspace: {planes and plane} plane "
                     "through the worst pose")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        plt.close(fig)
        out.append(atomic_write(Path(folder) / f"{prefix}_{plane}.png", buf.getvalue()))
    return out
