"""The figure of a fit of several tips (``fit --tip A --tip B --plot``): per tip, the
position (and, for poses, orientation) error of every row before and after calibration,
train and test, with :mod:`urdfcal.report.plots`'s panels.

One PNG, or a self-contained HTML page (the PNG embedded as base64 and each tip's
residual summary). matplotlib's Agg canvas only, imported when a figure is drawn.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

from urdfcal.identify.row_errors import row_errors
from urdfcal.output import StrPath
from urdfcal.report.plots import _check_errors, _residual_panel, write_figure


def tip_errors(nominal, model, rows: dict, targets: dict) -> dict:
    """One tip's errors in :func:`urdfcal.report.plots.plot_fit`'s format (mm, deg):
    ``rows[split]`` its Measurements (q in its chain's order), ``targets[which]`` (K, 3)
    tip frame, m (None: the tip origin) of the ``nominal`` and the calibrated ``model``
    (world_T_tip, m)."""
    out: dict = {}
    for split, data in rows.items():
        if not len(data.q):
            continue
        entry = {}
        for which, chosen in (("nominal", nominal), ("calibrated", model)):
            e = row_errors(chosen, data, targets[which])
            entry[which] = {
                "position_mm": 1000.0 * e.distance,
                "orientation_deg": None if e.angle is None else np.degrees(e.angle),
                "lines": np.asarray(data.lines)[e.row],
            }
        out[split] = entry
    return out


def plot_tree_fit(
    path: StrPath,
    *,
    errors: dict[str, dict],
    title: str,
    summary: dict[str, list[str]],
    inputs=(),
    force: bool = False,
) -> Path:
    """Write the figure of ``errors`` (per tip, :func:`tip_errors`) to ``path`` (PNG, or
    HTML if it ends in ``.html``, with each tip's ``summary`` lines); return the real path.
    Through :func:`urdfcal.output.atomic_output` (refused if it exists and not ``force``,
    or is one of ``inputs``)."""
    splits = {tip: _check_errors(entry) for tip, entry in errors.items()}
    fig = _figure(splits, title)
    return write_figure(
        path, fig, lambda png: _page(title, png, summary), dpi=100, inputs=inputs, force=force
    )


def _figure(splits: dict[str, dict], title: str):
    """The Figure: a row per tip, its position errors per row and, for poses, beside them
    its orientation errors (log axes, against the file line)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    first = next(iter(splits.values()))
    pose = first["train"]["nominal"]["orientation_deg"] is not None
    columns = 2 if pose else 1
    fig = Figure(figsize=(7 * columns, 3.6 * len(splits) + 0.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(splits), columns, squeeze=False)
    for row, (tip, entry) in zip(axes, splits.items(), strict=True):
        panels = [("position_mm", "3-D position error (mm, log)")]
        if pose:
            panels.append(("orientation_deg", "orientation error (deg, log)"))
        for ax, (key, label) in zip(row, panels, strict=True):
            _residual_panel(ax, entry, key, set())
            ax.set_ylabel(label)
            ax.set_xlabel("line in the measurements file")
            ax.set_title(f"{tip}: before and after calibration", fontsize=10)
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=12)
    return fig


def _page(title: str, png: bytes, summary: dict[str, list[str]]) -> str:
    """The HTML page: the title, the figure and each tip's summary lines."""
    image = base64.b64encode(png).decode("ascii")
    items = "".join(
        f"<h2>{html.escape(tip)}</h2><ul>{''.join(f'<li>{html.escape(t)}</li>' for t in text)}</ul>"
        for tip, text in summary.items()
    )
    return (
        f'<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>{html.escape(title)}'
        f"</title></head><body><h1>{html.escape(title)}</h1>"
        f'<img alt="residuals per tip" src="data:image/png;base64,{image}">{items}'
        "</body></html>\n"
    )
