"""The 3-D view of a fit on the HTML page: the chain as the nominal and the calibrated URDF
place it, the measured points, and their residual vectors magnified.

Everything is drawn in the calibrated robot's base-link frame (m): the measured points are
mapped there by the fitted ``world_T_base``, the nominal chain by its own fitted base. A
chain is the polyline through the base-link origin, each actuated joint's frame (its child
link's origin) and the tip, at one measured configuration (a slider picks it). A residual
vector starts at a measured point and ends where a model puts that point, its length
multiplied by a stated magnification (one per model: the nominal and calibrated residuals
differ by orders of magnitude). The page draws on a canvas with a small inline script (an
orthographic projection, drag to turn, wheel to zoom): no library, nothing fetched.
"""

from __future__ import annotations

import html
import math

import numpy as np

from urdfcal.model.cpc import CpcModel
from urdfcal.model.spatial import axis_motions, invert_transforms
from urdfcal.output import strict_json
from urdfcal.report.residuals import predicted_points
from urdfcal.robot.chain import Chain

#: Points drawn at most (rows evenly subsampled beyond), configurations a chain is shown at.
MAX_POINTS = 5000
MAX_CHAINS = 400
#: The 95th-percentile residual is drawn about this fraction of the scene's size.
SHARE = 0.06
#: Residuals below this (m) are round-off: not magnified.
NEGLIGIBLE = 1e-9


def joint_points(chain: Chain, q: np.ndarray) -> np.ndarray:
    """(N, n + 2, 3) positions in the base-link frame (m) of the base-link origin, every
    actuated joint's frame and the tip, for joint values q (N, n), rad or m."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    current = np.broadcast_to(np.eye(4), (len(q), 4, 4))
    out = [current[:, :3, 3]]
    for i, joint in enumerate(chain.joints):
        current = current @ joint.origin @ axis_motions(joint.axis, joint.prismatic, q[:, i])
        out.append(current[:, :3, 3])
    out.append((current @ chain.tool)[:, :3, 3])
    return np.stack(out, axis=1)


def magnification(residuals: np.ndarray, size: float) -> float:
    """A round factor (1, 2 or 5 times a power of ten) that draws the 95th-percentile of
    the residual lengths (M,) as about SHARE of ``size`` (m); 1 when they are negligible."""
    lengths = np.linalg.norm(residuals, axis=-1)
    typical = float(np.percentile(lengths, 95)) if lengths.size else 0.0
    if typical < NEGLIGIBLE or size <= 0.0:
        return 1.0
    raw = SHARE * size / typical
    power = 10.0 ** math.floor(math.log10(raw))
    return max(1.0, max(step * power for step in (1.0, 2.0, 5.0) if step * power <= raw))


def build_scene(
    *,
    chain: Chain,
    calibrated_chain: Chain,
    nominal: CpcModel,
    calibrated: CpcModel,
    world_T_base: np.ndarray,
    data,
    nominal_targets: np.ndarray | None,
    targets: np.ndarray | None,
) -> dict:
    """The data of the view (JSON-ready) for the rows of ``data`` (a
    :class:`~urdfcal.data.measurements.Measurements`, train and test): ``chain`` and
    ``nominal`` the URDF as given (with its fitted base), ``calibrated_chain`` the written
    URDF and ``world_T_base`` its base in the measurement frame, ``calibrated`` the
    identified model; ``targets`` (K, 3) on the tip link (None: the tip origin)."""
    base_T_world = invert_transforms(world_T_base)
    n_rows = len(data.q)
    rows = np.unique(np.linspace(0, n_rows - 1, min(n_rows, MAX_POINTS)).round().astype(int))
    q = data.q[rows]
    if data.poses is not None:
        measured = data.poses[rows][:, None, :3, 3]
        predicted = {
            "nominal": nominal.fk(q)[:, None, :3, 3],
            "calibrated": calibrated.fk(q)[:, None, :3, 3],
        }
    else:
        measured = data.points[rows]
        zero = np.zeros((measured.shape[1], 3))
        predicted = {
            "nominal": predicted_points(
                nominal, q, zero if nominal_targets is None else nominal_targets
            ),
            "calibrated": predicted_points(calibrated, q, zero if targets is None else targets),
        }
    seen = np.all(np.isfinite(measured), axis=2)
    row_of = np.broadcast_to(np.arange(len(rows))[:, None], seen.shape)[seen]

    def to_base(points: np.ndarray) -> np.ndarray:
        return points @ base_T_world[:3, :3].T + base_T_world[:3, 3]

    points = to_base(measured[seen])
    residual = {k: to_base(v[seen]) - points for k, v in predicted.items()}
    shown = np.unique(np.linspace(0, len(rows) - 1, min(len(rows), MAX_CHAINS)).round())
    shown = shown.astype(int)
    # the nominal chain's base in the calibrated base frame: W_nominal = fk_model · fk_urdf⁻¹
    nominal_world_T_base = nominal.fk(q[:1])[0] @ invert_transforms(chain.fk(q[:1])[0])
    chains = {
        "nominal": _apply(base_T_world @ nominal_world_T_base, joint_points(chain, q[shown])),
        "calibrated": joint_points(calibrated_chain, q[shown]),
    }
    everything = np.concatenate([points, *(c.reshape(-1, 3) for c in chains.values())])
    size = float(np.linalg.norm(everything.max(axis=0) - everything.min(axis=0)))
    return {
        "frame": f"base link '{chain.base}' of the calibrated robot, m",
        "joints": ["base", *chain.names, chain.tip],
        "lines": data.lines[rows][row_of].tolist(),
        "split": data.split[rows][row_of].tolist(),
        "row": row_of.tolist(),
        "points": _round(points, 7),
        "residual": {k: _round(v, 9) for k, v in residual.items()},
        "magnification": {k: magnification(v, size) for k, v in residual.items()},
        "chain_rows": shown.tolist(),
        "chain_lines": data.lines[rows][shown].tolist(),
        "chains": {k: _round(v, 7) for k, v in chains.items()},
        "size": size,
    }


def _apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ T[:3, :3].T + T[:3, 3]


def _round(values: np.ndarray, digits: int) -> list:
    return np.round(values, digits).tolist()


def scene_html(scene: dict) -> str:
    """The view's HTML: a canvas, its controls, the scene as JSON and the inline script."""
    m = scene["magnification"]
    data = strict_json(scene, indent=None).replace("</", "<\\/")  # for JSON.parse
    caption = (
        f"In the {html.escape(scene['frame'])}. Red: nominal URDF (with its fitted base); "
        "blue: calibrated URDF. Dots: measured points (grey train, black ring test; orange: "
        "the configuration the chains are shown at). Lines from each measured point to where "
        f"the model puts it: nominal residuals magnified ×{m['nominal']:g}, calibrated "
        f"residuals ×{m['calibrated']:g}. Drag to turn, wheel to zoom."
    )
    return f"""<h2>3-D view</h2>
<div id="v3d"><canvas id="v3d-canvas" width="1100" height="700"
style="border:1px solid #ccc;cursor:grab;max-width:100%"></canvas>
<div><label><input type="checkbox" id="v3d-nominal" checked> nominal chain</label>
<label><input type="checkbox" id="v3d-calibrated" checked> calibrated chain</label>
<label><input type="checkbox" id="v3d-points" checked> measured points</label>
<label><input type="checkbox" id="v3d-rn" checked> nominal residuals ×{m["nominal"]:g}</label>
<label><input type="checkbox" id="v3d-rc" checked> calibrated residuals ×{m["calibrated"]:g}</label>
</div><div><label>chains at file line <span id="v3d-line"></span>:
<input type="range" id="v3d-row" min="0" max="{len(scene["chain_rows"]) - 1}" value="0"
style="width:500px"></label></div>
<p style="max-width:1100px">{caption}</p></div>
<script type="application/json" id="v3d-data">{data}</script>
<script>{_SCRIPT}</script>
"""


_SCRIPT = r"""
(function () {
  const S = JSON.parse(document.getElementById("v3d-data").textContent);
  const canvas = document.getElementById("v3d-canvas"), ctx = canvas.getContext("2d");
  const el = (id) => document.getElementById(id);
  const all = S.points.concat(S.chains.nominal.flat(), S.chains.calibrated.flat());
  const lo = [0, 1, 2].map((k) => Math.min(...all.map((p) => p[k])));
  const hi = [0, 1, 2].map((k) => Math.max(...all.map((p) => p[k])));
  const centre = [0, 1, 2].map((k) => (lo[k] + hi[k]) / 2);
  let yaw = -0.7, pitch = 0.35, zoom = 1, drag = null;
  function project(p) {
    const x = p[0] - centre[0], y = p[1] - centre[1], z = p[2] - centre[2];
    const u = Math.cos(yaw) * x - Math.sin(yaw) * y;
    const d = Math.sin(yaw) * x + Math.cos(yaw) * y;
    const v = Math.cos(pitch) * z - Math.sin(pitch) * d;
    const scale = zoom * 0.9 * Math.min(canvas.width, canvas.height) / (S.size || 1);
    return [canvas.width / 2 + scale * u, canvas.height / 2 - scale * v];
  }
  function line(a, b, colour, width) {
    const p = project(a), q = project(b);
    ctx.strokeStyle = colour; ctx.lineWidth = width;
    ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
  }
  function dot(a, colour, radius, ring) {
    const p = project(a);
    ctx.beginPath(); ctx.arc(p[0], p[1], radius, 0, 2 * Math.PI);
    if (ring) { ctx.strokeStyle = colour; ctx.lineWidth = 1; ctx.stroke(); }
    else { ctx.fillStyle = colour; ctx.fill(); }
  }
  function chain(points, colour) {
    for (let k = 1; k < points.length; k++) line(points[k - 1], points[k], colour, 3);
    points.forEach((p) => dot(p, colour, 4, false));
  }
  function residuals(key, colour) {
    const m = S.magnification[key], r = S.residual[key];
    S.points.forEach((p, k) => line(p, [p[0] + m * r[k][0], p[1] + m * r[k][1],
      p[2] + m * r[k][2]], colour, 1));
  }
  function draw() {
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    const axis = S.size * 0.08, o = [0, 0, 0];
    [["x", [axis, 0, 0], "#c00"], ["y", [0, axis, 0], "#0a0"], ["z", [0, 0, axis], "#00c"]]
      .forEach(([name, end, colour]) => {
        line(o, end, colour, 2); const p = project(end);
        ctx.fillStyle = colour; ctx.font = "12px sans-serif"; ctx.fillText(name, p[0] + 3, p[1]);
      });
    const row = +el("v3d-row").value, chosen = S.chain_rows[row];
    el("v3d-line").textContent = S.chain_lines[row];
    if (el("v3d-points").checked) {
      S.points.forEach((p, k) => dot(p, S.split[k] === "test" ? "#000" : "#888", 2.5,
        S.split[k] === "test"));
    }
    if (el("v3d-rn").checked) residuals("nominal", "rgba(214,39,40,0.8)");
    if (el("v3d-rc").checked) residuals("calibrated", "rgba(31,119,180,0.9)");
    if (el("v3d-nominal").checked) chain(S.chains.nominal[row], "rgba(214,39,40,0.75)");
    if (el("v3d-calibrated").checked) chain(S.chains.calibrated[row], "rgba(31,119,180,0.75)");
    S.points.forEach((p, k) => { if (S.row[k] === chosen) dot(p, "#f80", 5, false); });
  }
  canvas.addEventListener("mousedown", (e) => { drag = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", () => { drag = null; });
  window.addEventListener("mousemove", (e) => {
    if (!drag) return;
    yaw += (e.clientX - drag[0]) * 0.01;
    pitch = Math.max(-1.5, Math.min(1.5, pitch + (e.clientY - drag[1]) * 0.01));
    drag = [e.clientX, e.clientY]; draw();
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault(); zoom *= Math.exp(-e.deltaY * 0.001); draw();
  }, { passive: false });
  document.querySelectorAll("#v3d input").forEach((i) => i.addEventListener("input", draw));
  draw();
})();
"""
