"""Matplotlib figures (Agg backend, files only; no display needed).

Every function writes a PNG atomically and returns its path. Units are in the
axis labels.
"""

from __future__ import annotations

import io
import os
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pincal.io.atomic import atomic_write

__all__ = [
    "save_figure",
    "outside_legend",
    "plot_verification",
    "plot_identification_by_pose_set",
    "plot_reduction_vs_noise",
    "plot_error_bars",
    "plot_histograms",
    "plot_singular_values",
]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def outside_legend(target: Any, **kw: Any) -> Any:
    """A legend to the right of the axes (or of the figure), where it can hide no bar, line
    or label; ``savefig(bbox_inches="tight")`` keeps it in the picture."""
    kw.setdefault("fontsize", 8)
    if hasattr(target, "legends"):  # a figure: one legend for all its axes
        handles, labels = target.axes[0].get_legend_handles_labels()
        return target.legend(handles, labels, loc="outside right upper", **kw)
    return target.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kw)


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 110) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    _plt().close(fig)
    return atomic_write(path, buf.getvalue())


def plot_verification(true: np.ndarray, predicted: dict[str, np.ndarray], path_pos: str | Path,
                      path_rot: str | Path) -> tuple[Path, Path]:
    """Figures 4-5: true vs predicted position (mm) and orientation (deg) errors along a path."""
    plt = _plt()
    out = []
    for kind, sl, scale, unit, path in (("position", slice(0, 3), 1e3, "mm", path_pos),
                                         ("orientation", slice(3, 6), np.degrees(1.0), "deg", path_rot)):
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True, layout="constrained")
        labels = ("x", "y", "z") if kind == "position" else ("ωx", "ωy", "ωz")
        for k, ax in enumerate(axes):
            n = np.arange(1, len(true) + 1)
            ax.plot(n, true[:, sl][:, k] * scale, "k-", lw=2, label="forward kinematics (true)")
            for (name, pred), style in zip(predicted.items(), ("--", ":")):
                ax.plot(n, pred[:, sl][:, k] * scale, style, lw=1.5, label=f"{name} model")
            ax.set_ylabel(f"δ{labels[k]} [{unit}]")
            ax.grid(alpha=0.3)
        outside_legend(axes[0])
        axes[-1].set_xlabel("pose along the path")
        fig.suptitle(f"Model verification: {kind} error (paper Section 5.1)")
        out.append(save_figure(fig, path))
    return out[0], out[1]


def _mean_by(rows: Sequence[dict], keys: Sequence[str], value: str) -> dict[tuple, float]:
    acc: dict[tuple, list[float]] = defaultdict(list)
    for r in rows:
        acc[tuple(r[k] for k in keys)].append(r[value])
    return {k: float(np.mean(v)) for k, v in acc.items()}


def plot_identification_by_pose_set(rows: Sequence[dict], error_set: str, path: str | Path) -> Path:
    """Figures 6-8: identification error reduction [%] vs pose set, per method and model."""
    plt = _plt()
    sub = [r for r in rows if r["error_set"] == error_set]
    pose_sets = sorted({r["pose_set"] for r in sub})
    noises = sorted({r["noise_mm"] for r in sub})
    models = sorted({r["model"] for r in sub})
    methods = sorted({r["method"] for r in sub})
    fig, axes = plt.subplots(1, len(models), figsize=(5 * len(models), 4), squeeze=False,
                             layout="constrained")
    means = _mean_by(sub, ("model", "method", "noise_mm", "pose_set"), "param_reduction_pct")
    for ax, model in zip(axes[0], models):
        width = 0.8 / (len(methods) * len(noises))
        k = 0
        for method in methods:
            for noise in noises:
                vals = [means.get((model, method, noise, p), np.nan) for p in pose_sets]
                ax.bar(np.arange(len(pose_sets)) + (k - (len(methods) * len(noises) - 1) / 2) * width,
                       vals, width, label=f"{method}, noise {noise:g} mm")
                k += 1
        ax.set_xticks(np.arange(len(pose_sets)), [f"set {p}" for p in pose_sets])
        ax.set_ylabel("identification error reduction [%]")
        ax.set_title(f"{model} model")
        ax.axhline(0, color="k", lw=0.8)
        ax.grid(alpha=0.3, axis="y")
    outside_legend(fig, fontsize=7)
    fig.suptitle(f"Parameter error set {error_set}: identification vs pose set (paper Figures 6-8)")
    return save_figure(fig, path)


def plot_reduction_vs_noise(rows: Sequence[dict], value: str, ylabel: str, path: str | Path,
                            pose_set: str = "3", model: str = "physical",
                            evaluation: str = "") -> Path:
    """Figures 9-10: pose error reduction [%] vs measurement noise, per error set and method
    (``evaluation``: how "after" was evaluated, for the title)."""
    plt = _plt()
    sub = [r for r in rows if r["pose_set"] == pose_set and r["model"] == model]
    means = _mean_by(sub, ("error_set", "method", "noise_mm"), value)
    fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
    for es in sorted({r["error_set"] for r in sub}):
        for method, style in zip(sorted({r["method"] for r in sub}), ("-o", "--s")):
            noises = sorted({r["noise_mm"] for r in sub})
            ax.semilogx(noises, [means.get((es, method, n), np.nan) for n in noises], style,
                        label=f"set {es}, {method}")
    ax.set_xlabel("measurement noise σ [mm]")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    outside_legend(ax)
    ax.set_title(f"pose set {pose_set}, {model} model (paper Figures 9-10)"
                 + (f"\nafter: {evaluation}" if evaluation else ""), fontsize=10)
    return save_figure(fig, path)


def plot_error_bars(ids: Sequence[str], before: np.ndarray, after: dict[str, np.ndarray],
                    unit: str, title: str, path: str | Path) -> Path:
    """Figures 13-14: per-pose absolute errors before and after calibration."""
    plt = _plt()
    n = len(ids)
    k = 1 + len(after)
    width = 0.8 / k
    fig, ax = plt.subplots(figsize=(max(8, 0.35 * n), 4), layout="constrained")
    x = np.arange(n)
    ax.bar(x - 0.4 + width / 2, before, width, label="before", color="#999999")
    for j, (name, vals) in enumerate(after.items(), start=1):
        ax.bar(x - 0.4 + width / 2 + j * width, vals, width, label=f"after ({name})")
    ax.set_xticks(x, list(ids), rotation=90, fontsize=7)
    ax.set_yscale("log")  # before and after differ by orders of magnitude
    ax.set_ylabel(f"absolute error [{unit}] (log scale)")
    ax.set_title(title)
    outside_legend(ax)
    ax.grid(alpha=0.3, axis="y")
    return save_figure(fig, path)


def plot_histograms(data: dict[str, np.ndarray], unit: str, title: str, path: str | Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4), layout="constrained")
    allv = np.concatenate([v for v in data.values() if len(v)])
    bins = np.linspace(0, allv.max() * 1.05 if allv.size and allv.max() > 0 else 1, 30)
    for name, v in data.items():
        ax.hist(v, bins=bins, alpha=0.55, label=name)
    ax.set_xlabel(f"absolute error [{unit}]")
    ax.set_ylabel("poses")
    ax.set_title(title)
    outside_legend(ax)
    return save_figure(fig, path)


def plot_singular_values(sv: np.ndarray, rank: int, path: str | Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
    k = np.arange(1, len(sv) + 1)
    ax.semilogy(k[:rank], sv[:rank], "o", label="identifiable")
    if rank < len(sv):
        ax.semilogy(k[rank:], np.maximum(sv[rank:], 1e-18), "x", color="red", label="dropped")
    ax.set_xlabel("index")
    ax.set_ylabel("singular value (column-scaled)")
    ax.set_title("Singular values of the identification Jacobian")
    ax.grid(alpha=0.3, which="both")
    outside_legend(ax)
    return save_figure(fig, path)
