"""Figures of a fit: residuals before and after, held-out errors, per-joint corrections.

:func:`plot_fit` writes one PNG, or a self-contained HTML page (the same figure embedded
as a base64 PNG, the report's summary tables and, given a scene, the 3-D view of
:mod:`urdfcal.report.view3d`). matplotlib is imported only when a
figure is drawn, and only its Agg canvas is used (no pyplot, no global backend change).
"""

from __future__ import annotations

import base64
import html
import io
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from urdfcal.errors import OutputError
from urdfcal.output import StrPath, atomic_output

NOMINAL_COLOUR = "#d62728"
CALIBRATED_COLOUR = "#1f77b4"
SPLIT_MARKERS = {"train": "o", "test": "^"}


def plot_fit(
    path: StrPath,
    *,
    report: dict,
    errors: dict,
    inputs: Sequence[StrPath] = (),
    force: bool = False,
    scene: dict | None = None,
) -> Path:
    """Write the fit figure to `path` (PNG, or HTML if `path` ends in ``.html``); return
    the real path written.

    `report` is the dict of :func:`urdfcal.report.report.build_report`; the figure uses its
    ``joints[*].change``, ``refinement.parameter_std`` and ``refinement.outliers`` when
    present, and the HTML page its summary tables. `errors` holds the per-point errors,
    in mm and deg (not the m and rad of :mod:`urdfcal.report.residuals`)::

        {"train": {"nominal":    {"position_mm": (M,), "orientation_deg": (N,) or None,
                                  "lines": (M,)},
                   "calibrated": {...same keys...}},
         "test":  {...same as "train"...}}          # optional: missing or None if no test rows

    ``position_mm``: one 3-D position error per observed point (as
    :func:`~urdfcal.report.residuals.position_errors`, times 1000): M = N rows for pose and
    position data, one per seen target for target data. ``lines``: (M,) int, the file
    line number of each point's row. ``orientation_deg``: one angle per row (pose data
    only, where M = N and the rows are in the same order), else None. Nominal and
    calibrated of a split must have the same ``lines``.

    ``scene`` (:func:`urdfcal.report.view3d.build_scene`) adds the 3-D view to an HTML page.

    The file goes through :func:`urdfcal.output.atomic_output` (refused if it exists
    and not `force`, or if it is one of `inputs`; no partial file on error).
    """
    fig = _figure(report, _check_errors(errors))
    return write_figure(
        path,
        fig,
        lambda png: _html_page(report, png, scene),
        dpi=110,
        inputs=inputs,
        force=force,
    )


def write_figure(
    path: StrPath,
    fig,
    page: Callable[[bytes], str],
    *,
    dpi: int,
    inputs: Sequence[StrPath] = (),
    force: bool = False,
) -> Path:
    """Write the matplotlib figure ``fig`` to ``path``: a PNG at ``dpi``, or, if ``path``
    ends in ``.html``, the page ``page(png bytes)``; through
    :func:`urdfcal.output.atomic_output` (refused if it exists and not ``force``, or is one
    of ``inputs``; no partial file on error). Returns the real path written."""
    as_html = os.fspath(path).lower().endswith(".html")
    with atomic_output(
        path, inputs=inputs, force=force, suffix=".html" if as_html else ".png"
    ) as tmp:
        buffer = io.BytesIO()  # rendered in memory, written through the temporary's descriptor
        fig.savefig(buffer, format="png", dpi=dpi)
        try:
            if as_html:
                tmp.write_text(page(buffer.getvalue()), encoding="utf-8")
            else:
                tmp.write_bytes(buffer.getvalue())
        except OSError as err:
            raise OutputError(f"cannot write {os.fspath(path)}: {err.strerror}") from err
    return Path(os.path.realpath(path))


def _check_errors(errors: dict) -> dict:
    """``{split: {which: {position_mm, orientation_deg, lines}}}`` as float/int arrays, the
    empty or missing splits left out; ValueError on inconsistent shapes."""
    out = {}
    for split in ("train", "test"):
        entry = errors.get(split)
        if not entry:
            continue
        checked = {}
        for which in ("nominal", "calibrated"):
            e = entry[which]
            pos = np.asarray(e["position_mm"], dtype=float).ravel()
            lines = np.asarray(e["lines"], dtype=np.int64).ravel()
            ori = e.get("orientation_deg")
            ori = None if ori is None else np.asarray(ori, dtype=float).ravel()
            if len(lines) != len(pos):
                raise ValueError(
                    f"errors[{split!r}][{which!r}]: {len(pos)} position errors but "
                    f"{len(lines)} lines"
                )
            if ori is not None and len(ori) != len(pos):
                raise ValueError(
                    f"errors[{split!r}][{which!r}]: {len(ori)} orientation errors but "
                    f"{len(pos)} position errors (orientation is for pose data, one per row)"
                )
            checked[which] = {"position_mm": pos, "orientation_deg": ori, "lines": lines}
        if len(checked["nominal"]["position_mm"]):
            out[split] = checked
    if "train" not in out:
        raise ValueError("errors['train'] has no position errors")
    return out


def _figure(report: dict, splits: dict):
    """The matplotlib Figure: (a) position residuals per row, (b) orientation residuals
    (pose data), then the histogram and the joint corrections."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    has_ori = splits["train"]["nominal"]["orientation_deg"] is not None
    ratios = [0.07, 1.0, 0.8, 1.15] if has_ori else [0.08, 1.0, 1.25]
    fig = Figure(figsize=(12, 12.5 if has_ori else 10), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(len(ratios), 2, height_ratios=ratios, width_ratios=[1, 1.15])
    outlier_lines = {o["line"] for o in (report.get("refinement") or {}).get("outliers", [])}

    label, noun = _position_label(report)
    ax_pos = fig.add_subplot(grid[1, :])
    _residual_panel(ax_pos, splits, "position_mm", outlier_lines)
    ax_pos.set_ylabel(f"{label} (mm, log)")
    ax_pos.set_title(f"(a) {noun.capitalize()} per measured point, before and after calibration")
    if has_ori:
        ax_ori = fig.add_subplot(grid[2, :], sharex=ax_pos)
        _residual_panel(ax_ori, splits, "orientation_deg", outlier_lines)
        ax_ori.set_ylabel("orientation error (deg, log)")
        ax_ori.set_title("(b) Orientation error per row, before and after calibration")
        ax_ori.set_xlabel("line in the measurements file")
    else:
        ax_pos.set_xlabel("line in the measurements file")

    letters = iter("cd" if has_ori else "bc")
    _histogram_panel(fig.add_subplot(grid[-1, 0]), splits, next(letters), label, noun)
    corrections = grid[-1, 1].subgridspec(2, 1, hspace=0.05)
    ax_t = fig.add_subplot(corrections[0])
    ax_r = fig.add_subplot(corrections[1], sharex=ax_t)
    _corrections_panel(ax_t, ax_r, report, next(letters))
    legend = fig.add_subplot(grid[0, :])  # a row of its own: panel (a)'s legend
    legend.axis("off")
    handles, labels = ax_pos.get_legend_handles_labels()
    key = legend.legend(handles, labels, loc="center", ncol=len(labels), fontsize=9, frameon=False)
    # legend markers of one size, however small the points of a large file are
    for handle, label in zip(key.legend_handles, labels, strict=True):
        handle.set_sizes([70.0 if "outlier" in label else 40.0 if "test" in label else 25.0])
    fig.suptitle(_title(report), fontsize=12)
    return fig


def _position_label(report: dict) -> tuple[str, str]:
    """(axis label, plural noun) of the ``position_mm`` errors of the report's data kind:
    a contact row's distance to its plane or point, a camera row's marker position error
    in the camera frame, else the 3-D position error in the measurement frame."""
    data = report.get("data", {})
    kind = data.get("kind")
    if kind == "plane":
        return "distance to the plane", "distances to the plane"
    if kind == "point":
        return "distance to the point", "distances to the point"
    if data.get("pose_of") == "world-in-tip":
        return "marker position error in the camera frame", "marker position errors"
    return "3-D position error", "position errors"


def _title(report: dict) -> str:
    inputs = report.get("inputs", {})
    data = report.get("data", {})
    rows = data.get("rows", {})
    names = ", ".join(Path(str(inputs[k])).name for k in ("urdf", "data") if inputs.get(k))
    kind = data.get("kind", "?")
    count = f"{rows.get('train', '?')} train + {rows.get('test', 0)} test rows"
    method = (report.get("method") or {}).get("path", "")
    return f"urdfcal fit: {names} ({kind} data, {count}; {method})"


def _residual_panel(ax, splits: dict, key: str, outlier_lines: set) -> None:
    """Errors against file line on a log axis: colour = nominal/calibrated, marker = split."""
    values = [e[key] for s in splits.values() for e in s.values()]
    positive = np.concatenate(values)
    positive = positive[positive > 0]
    floor = positive.min() if len(positive) else 1e-9
    n_points = sum(len(v) for v in values)
    size = float(np.clip(4000.0 / max(n_points, 1), 4.0, 22.0))
    for split, entry in splits.items():
        marker = SPLIT_MARKERS[split]
        for which, colour in (("nominal", NOMINAL_COLOUR), ("calibrated", CALIBRATED_COLOUR)):
            e = entry[which]
            y = np.maximum(e[key], floor)
            hollow = split == "test"
            ax.scatter(
                e["lines"],
                y,
                s=size * (1.6 if hollow else 1.0),
                marker=marker,
                facecolors="none" if hollow else colour,
                edgecolors=colour,
                linewidths=0.8,
                alpha=0.8,
                label=f"{split}, {which}",
            )
    if outlier_lines:
        e = splits["train"]["calibrated"]
        mask = np.isin(e["lines"], sorted(outlier_lines))
        ax.scatter(
            e["lines"][mask],
            np.maximum(e[key][mask], floor),
            s=size * 6,
            marker="o",
            facecolors="none",
            edgecolors="black",
            linewidths=1.2,
            label=f"outlier rows flagged by the fit ({len(outlier_lines)})",
        )
    ax.set_yscale("log")
    ax.grid(True, which="major", alpha=0.3)


def _histogram_panel(ax, splits: dict, letter: str, label: str, noun: str) -> None:
    """Panel ``letter``: log-binned histogram of held-out (else train) position errors
    before and after (axis ``label``, ``noun`` in the title: see :func:`_position_label`)."""
    split = "test" if "test" in splits else "train"
    entry = splits[split]
    data = {w: entry[w]["position_mm"] for w in ("nominal", "calibrated")}
    allv = np.concatenate(list(data.values()))
    positive = allv[allv > 0]
    lo = positive.min() if len(positive) else 1e-6
    hi = max(positive.max() if len(positive) else 1.0, lo * 10)
    n_bins = int(np.clip(3 * np.sqrt(len(allv)), 12, 60))
    bins = np.geomspace(lo / 1.05, hi * 1.05, n_bins)
    for which, colour in (("nominal", NOMINAL_COLOUR), ("calibrated", CALIBRATED_COLOUR)):
        v = np.maximum(data[which], lo)
        rms = float(np.sqrt(np.mean(data[which] ** 2)))
        ax.hist(v, bins=bins, color=colour, alpha=0.55, label=f"{which} (RMS {rms:.3g} mm)")
        ax.axvline(rms, color=colour, linestyle="--", linewidth=1.2)
    ax.set_xscale("log")
    ax.set_xlabel(f"{label} (mm, log)")
    ax.set_ylabel("points")
    n = len(data["nominal"])
    if split == "test":
        ax.set_title(f"({letter}) Held-out (test) {noun}, {n} points")
    else:
        ax.set_title(f"({letter}) Train {noun}, {n} points\n(no test split: not held out)")
    ax.legend(fontsize=8, title="dashed: RMS", title_fontsize=8)
    ax.grid(True, alpha=0.3)


def _joint_stds(report: dict) -> dict[str, tuple[float, float]]:
    """Per report joint: (translation std mm, rotation std deg) from the report's
    ``parameter_std``, NaN where it has none.

    The CPC parameters ``<joint i>.x/y, rot_x/rot_y`` perturb the link from joint frame i
    to the next one, which :func:`urdfcal.model.cpc.urdf_from_cpc` writes into the origin of
    joint i+1 (the last link into the last tool joint; without tool joints the last two
    links both go into the last joint's origin). Joint 1's origin is kept (the base
    parameters go into ``world_T_base``). A joint's std is √(Σ σx² + σy²) over those
    links, and likewise √(Σ σrx² + σry²).
    """
    stds = (report.get("refinement") or {}).get("parameter_std") or {}
    joints = report.get("joints", [])
    actuated = [j["name"] for j in joints if j["type"] != "fixed"]
    fixed = [j["name"] for j in joints if j["type"] == "fixed"]
    links = {actuated[k]: [actuated[k - 1]] for k in range(1, len(actuated))}
    if actuated and fixed:
        links[fixed[-1]] = [actuated[-1]]
    elif actuated:
        links[actuated[-1]] = actuated[-2:]
    out = {}
    for joint in joints:
        owners = links.get(joint["name"], [])
        pair = []
        for keys in (("x_mm", "y_mm"), ("rot_x_deg", "rot_y_deg")):
            values = [stds.get(f"{o}.{k}") for o in owners for k in keys]
            ok = owners and all(v is not None for v in values)
            pair.append(float(np.sqrt(np.sum(np.square(values)))) if ok else float("nan"))
        out[joint["name"]] = (pair[0], pair[1])
    return out


def _corrections_panel(ax_t, ax_r, report: dict, letter: str) -> None:
    """Panel ``letter``: bars of each joint's origin translation (mm) and rotation (deg)
    change, ±1σ."""
    joints = report.get("joints", [])
    names = [j["name"] for j in joints]
    x = np.arange(len(names))
    stds = _joint_stds(report)
    kind = report.get("data", {}).get("kind")
    contact = kind in ("plane", "point")
    absorbed = f"kept:\nthe {kind}s\nabsorb it" if contact else "kept:\nworld_T_base\nabsorbs it"
    for ax, key, index, label, colour in (
        (ax_t, "translation_mm", 0, "translation (mm)", "#2ca02c"),
        (ax_r, "rotation_deg", 1, "rotation (deg)", "#9467bd"),
    ):
        heights = np.array([j["change"][key] for j in joints], dtype=float)
        err = np.array([stds[n][index] for n in names], dtype=float)
        has = np.isfinite(err)
        ax.bar(x, heights, color=colour, alpha=0.8, width=0.6)
        if has.any():
            ax.errorbar(
                x[has],
                heights[has],
                yerr=err[has],
                fmt="none",
                ecolor="black",
                capsize=4,
                linewidth=1.0,
            )
        top = max(float(np.max(heights + np.nan_to_num(err), initial=0.0)), 1e-9) * 1.18
        ax.set_ylim(0, top)
        ax.set_ylabel(label)
        ax.grid(True, axis="y", alpha=0.3)
        for i, j in enumerate(joints):
            if j["type"] != "fixed" and i == 0 and j["change"][key] < 1e-9:
                ax.text(
                    i,
                    top * 0.03,
                    absorbed,
                    ha="center",
                    va="bottom",
                    fontsize=7,
                    color="0.35",
                )
    ax_t.set_title(f"({letter}) Per-joint origin corrections (calibrated vs nominal URDF)")
    ax_t.tick_params(labelbottom=False)
    ax_r.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    if any(np.isfinite(v).any() for v in stds.values()):
        caption = (
            "Error bars: ±1 std of the identified CPC parameters (least-squares covariance) of\n"
            "the link ending at the joint: √(σx²+σy²) of its offsets, √(σrx²+σry²) of its\n"
            "rotations. No bar: the report has no std for that link."
        )
    else:
        caption = "No error bars: the report has no parameter std (no least-squares refinement)."
    ax_r.set_xlabel(caption, fontsize=8, labelpad=6)


def _html_page(report: dict, png: bytes, scene: dict | None = None) -> str:
    """A self-contained page: the figure as a data URI, the 3-D view (given a scene), then
    the summary tables."""
    e = html.escape
    image = base64.b64encode(png).decode("ascii")
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(_title(report))}</title>",
        "<style>body{font-family:sans-serif;margin:2em;max-width:1200px}"
        "table{border-collapse:collapse;margin:1em 0}"
        "th,td{border:1px solid #ccc;padding:3px 8px}td.n{text-align:right}"
        "img{max-width:100%}</style></head><body>",
        f"<h1>{e(_title(report))}</h1>",
        f'<img alt="fit residuals and per-joint corrections" src="data:image/png;base64,{image}">',
    ]
    if scene is not None:
        from urdfcal.report.view3d import scene_html

        parts.append(scene_html(scene))
    method = report.get("method") or {}
    if method:
        parts.append(
            f"<p>Method: {e(str(method.get('path')))} ({e(str(method.get('reason')))})</p>"
        )
    parts.append("<h2>Residuals</h2>")
    parts.append(_residual_table(report))
    parts.append("<h2>Per-joint changes</h2>")
    parts.append(_joint_table(report))
    parts.append(
        "<p>Δ: calibrated minus nominal URDF origin. σ: the std of the identified CPC "
        "parameters of the link that ends at the joint (√(σx²+σy²) of its offsets, "
        "√(σrx²+σry²) of its rotations), from the least-squares covariance; – where the "
        "report has none.</p>"
    )
    ref = report.get("refinement")
    if ref:
        parts.append("<h2>Least squares</h2>")
        parts.append(_refinement_list(ref))
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _cell(value, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return '<td class="n">–</td>'
    return f'<td class="n">{value:{fmt}}</td>'


def _residual_table(report: dict) -> str:
    head = (
        "<tr><th>split</th><th>model</th><th>points</th><th>mean mm</th><th>RMS mm</th>"
        "<th>max mm</th><th>mean deg</th><th>RMS deg</th><th>max deg</th></tr>"
    )
    rows = []
    for split in ("train", "test"):
        for which in ("nominal", "calibrated"):
            entry = ((report.get("residuals") or {}).get(split) or {}).get(which)
            if not entry:
                continue
            p, o = entry["position_mm"], entry.get("orientation_deg") or {}
            rows.append(
                f"<tr><td>{split}</td><td>{which}</td>{_cell(p['count'], 'd')}"
                + "".join(_cell(p[k], ".4f") for k in ("mean", "rms", "max"))
                + "".join(_cell(o.get(k), ".4f") for k in ("mean", "rms", "max"))
                + "</tr>"
            )
    return "<table>" + head + "".join(rows) + "</table>"


def _joint_table(report: dict) -> str:
    stds = _joint_stds(report)
    head = (
        "<tr><th>joint</th><th>type</th><th>Δ translation mm</th><th>σ mm (CPC)</th>"
        "<th>Δ rotation deg</th><th>σ deg (CPC)</th><th>axis tilt deg</th></tr>"
    )
    rows = []
    for j in report.get("joints", []):
        c = j["change"]
        s_t, s_r = stds.get(j["name"], (float("nan"), float("nan")))
        rows.append(
            f"<tr><td>{html.escape(j['name'])}</td><td>{html.escape(j['type'])}</td>"
            f"{_cell(c['translation_mm'], '.3f')}{_cell(s_t, '.3f')}"
            f"{_cell(c['rotation_deg'], '.4f')}{_cell(s_r, '.4f')}{_cell(c['axis_deg'], '.4f')}"
            "</tr>"
        )
    return "<table>" + head + "".join(rows) + "</table>"


def _refinement_list(ref: dict) -> str:
    e = html.escape
    sigma = f"{ref.get('sigma_mm'):.4g} mm" if ref.get("sigma_mm") is not None else "–"
    if ref.get("sigma_deg") is not None:
        sigma += f", {ref['sigma_deg']:.4g} deg"
    sigma += " (estimated)" if ref.get("sigma_estimated") else " (given)"
    items = [
        "converged" if ref.get("converged") else f"NOT converged: {e(str(ref.get('message')))}",
        f"noise σ: {sigma}",
        f"rank {ref.get('rank')} of {ref.get('parameters')}, "
        f"condition {float(ref.get('condition', float('nan'))):.3g}",
    ]
    items += [f"not identifiable: {e(str(t))}" for t in ref.get("unidentifiable", [])]
    outliers = ref.get("outliers", [])
    if outliers:
        listed = ", ".join(f"{o['line']} ({o['normalised_residual']:.2f})" for o in outliers[:50])
        more = f" and {len(outliers) - 50} more" if len(outliers) > 50 else ""
        items.append(f"outlier rows, file line (normalised residual): {listed}{more}")
    else:
        items.append("no outlier rows")
    return "<ul>" + "".join(f"<li>{i}</li>" for i in items) + "</ul>"
