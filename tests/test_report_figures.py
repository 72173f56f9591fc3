"""The report's figures are readable: no legend hides a bar or a line, no axis label runs
into another axes. Checked on the drawn figures (display coordinates), for a report with
many validation poses."""

from __future__ import annotations

import numpy as np
import pytest

import pincal


def _overlap(a, b) -> float:
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return max(w, 0.0) * max(h, 0.0)


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    import pincal.report.plots as plots

    robot = pincal.load_geometry("seed-hexapod")
    actual = pincal.perturb(robot, errors="table2")
    meas = pincal.simulate(robot, actual, pincal.plan(robot, 30, design="random", seed=1).poses,
                           instrument="pose", noise=1e-5, seed=2)
    check = pincal.simulate(robot, actual, pincal.plan(robot, 60, design="random", seed=3).poses,
                            instrument="pose", noise=1e-5, seed=4)
    out = tmp_path_factory.mktemp("report")
    for method in ("linf", "ls"):
        cal = pincal.calibrate(robot, meas, method=method)
        cal.write(out / method, validation=pincal.validate(cal, check))
    captured = []
    real = plots.save_figure

    def keep(fig, path, dpi=110):
        fig.canvas.draw()
        captured.append((str(path), fig, fig.canvas.get_renderer()))
        return real(fig, path, dpi)

    mp = pytest.MonkeyPatch()
    mp.setattr(plots, "save_figure", keep)
    try:
        from pincal.report.html import build_report

        build_report(out, scene=False)
    finally:
        mp.undo()
    assert len(captured) >= 6
    return captured


def test_no_legend_hides_a_bar_or_a_line(figures):
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    for path, fig, renderer in figures:
        legends = [lg for ax in fig.axes for lg in ([ax.get_legend()] if ax.get_legend() else [])]
        legends += list(fig.legends)
        for lg in legends:
            box = lg.get_window_extent(renderer)
            for ax in fig.axes:
                for artist in ax.patches:
                    if isinstance(artist, Rectangle) and artist.get_height() > 0:
                        assert _overlap(box, artist.get_window_extent(renderer)) == 0, path
                for line in ax.lines:
                    if isinstance(line, Line2D) and len(line.get_xdata()):
                        xy = ax.transData.transform(np.column_stack(
                            [line.get_xdata(), line.get_ydata()]).astype(float))
                        inside = ((xy[:, 0] > box.x0) & (xy[:, 0] < box.x1)
                                  & (xy[:, 1] > box.y0) & (xy[:, 1] < box.y1))
                        assert not inside.any(), path


def test_no_axis_label_runs_into_another_axes(figures):
    for path, fig, renderer in figures:
        for ax in fig.axes:
            labels = [ax.yaxis.label, ax.xaxis.label, ax.title]
            for other in fig.axes:
                if other is ax:
                    continue
                frame = other.get_window_extent(renderer)
                for label in labels:
                    if label.get_text():
                        assert _overlap(label.get_window_extent(renderer), frame) == 0, path
            ticks = [t for t in ax.get_xticklabels() if t.get_text()]
            boxes = [t.get_window_extent(renderer) for t in ticks]
            for a, b in zip(boxes, boxes[1:]):
                assert _overlap(a, b) == 0, f"{path}: tick labels overlap"
