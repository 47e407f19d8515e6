"""How far the calibrated link frames move from nominal, against the true robot's own.

For each robot and seed: a perturbed "true" robot (``perturb_robot``: 2 mm per axis and up
to 0.5° on every joint origin and the last tool joint), noise-free full poses (7 per joint,
the closed form's protocol), ``calibrate``, the export of ``fit`` (``urdf_from_cpc`` and
``edit_urdf``), and the written URDF read back. Every origin the export can change (each
chain joint's own ``<origin>`` but joint 1's, which ``world_T_base`` holds unless
``--known-base``; the last tool joint's) is compared with the nominal one: the translation
change ‖Δt‖ (mm) and the rotation angle of Rnomᵀ R (deg), separately. Printed per case: the
largest change of the calibrated URDF and of the truth (which reproduces the same
kinematics), their ratio, and whether the fit is exact (URDF + world_T_base = truth to
1e-9). ``--known-base`` gives ``fit`` the true world_T_base (``--world-T-base FILE``):
joint 1's origin is then written and counts too.

Run: ``python scripts/frame_changes.py [--seeds 3] [--robots gantry ur5 ...] [--known-base]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from urdfcal.data.measurements import Measurements  # noqa: E402
from urdfcal.identify.calibrate import calibrate  # noqa: E402
from urdfcal.model.cpc import urdf_from_cpc  # noqa: E402
from urdfcal.model.gauge import origin_changes  # noqa: E402
from urdfcal.robot.chain import Chain, load_chain  # noqa: E402
from urdfcal.robot.export import edit_urdf  # noqa: E402
from urdfcal.simulate.truth import perturb_robot, protocol_configs, random_configs  # noqa: E402

SAMPLES = ROOT / "sample_robots"
FIXTURES = ROOT / "tests" / "fixtures"
ROBOTS = {
    **{p.stem: (p, None, "tool0") for p in sorted(SAMPLES.glob("*.urdf"))},
    "ur5": (FIXTURES / "ur5_robot.urdf", "base_link", "tool0"),
    "panda": (FIXTURES / "panda.urdf", "panda_link0", "panda_hand_tcp"),
    "iiwa": (FIXTURES / "kuka_iiwa_model.urdf", "lbr_iiwa_link_0", "lbr_iiwa_link_7"),
}


def own_origins(chain: Chain, known_base: bool) -> dict[str, np.ndarray]:
    """The origins (parent link to child link, (4, 4)) that the export may change."""
    joints = chain.joints if known_base else chain.joints[1:]
    own = {j.name: j.parent_T_joint for j in joints}
    if chain.tool_joints:
        own[chain.tool_joints[-1]] = chain.tool_origins[-1]
    return own


def changes(nominal: dict[str, np.ndarray], other: dict[str, np.ndarray]) -> np.ndarray:
    """Per origin: (‖Δt‖ m, rotation angle rad) of ``other`` against ``nominal``, (m, 2)."""
    names = list(nominal)
    return np.stack(
        origin_changes(
            np.array([nominal[k] for k in names]),
            np.array([other.get(k, nominal[k]) for k in names]),
        ),
        axis=1,
    )


def case(name: str, seed: int, known_base: bool, folder: Path) -> tuple[np.ndarray, ...]:
    """(calibrated max (2,), truth max (2,), fit error (m or rad)) of one robot and seed."""
    path, base, tip = ROBOTS[name]
    chain = load_chain(path, base=base, tip=tip)
    rng = np.random.default_rng(seed)
    truth = perturb_robot(chain, rng)
    W = truth.world_T_base
    q = protocol_configs(chain, 7, rng)
    data = Measurements.of_rows(chain.joints, q, poses=W @ truth.chain.fk(q))
    known = W if known_base else None
    model = calibrate(chain, data, world_T_base=known).model
    exported = urdf_from_cpc(model, chain, world_T_base=known)
    out = folder / f"{name}_{seed}.urdf"
    out.write_bytes(edit_urdf(path.read_bytes(), origins=exported.origins, axes=exported.axes))
    written = load_chain(out, base=chain.base, tip=chain.tip)
    q_test = random_configs(chain, 40, rng)
    error = np.max(np.abs(exported.world_T_base @ written.fk(q_test) - W @ truth.chain.fk(q_test)))
    nominal = own_origins(chain, known_base)
    calibrated = changes(nominal, own_origins(written, known_base))
    true = changes(nominal, {k: T for k, T in truth.origins.items() if k in nominal})
    return calibrated.max(0), true.max(0), error


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=list(ROBOTS))
    parser.add_argument("--known-base", action="store_true")
    args = parser.parse_args()
    print(
        f"{'robot':<16}{'seed':>5}{'cal mm':>10}{'true mm':>10}{'ratio':>7}"
        f"{'cal deg':>10}{'true deg':>10}{'ratio':>7}{'fit error':>11}"
    )
    worst = np.zeros(2)
    over = 0
    with tempfile.TemporaryDirectory() as folder:
        for name in args.robots:
            for seed in range(args.seeds):
                cal, true, error = case(name, seed, args.known_base, Path(folder))
                excess = cal - true
                over += bool(np.any(excess > np.array([1e-9, 1e-9])))
                ratio = cal / np.maximum(true, 1e-300)
                worst = np.maximum(worst, ratio)
                print(
                    f"{name:<16}{seed:>5}{1e3 * cal[0]:>10.4f}{1e3 * true[0]:>10.4f}"
                    f"{ratio[0]:>7.3f}{np.degrees(cal[1]):>10.4f}{np.degrees(true[1]):>10.4f}"
                    f"{ratio[1]:>7.3f}{error:>11.1e}"
                )
    print(
        f"worst ratio: translation {worst[0]:.4f}, rotation {worst[1]:.4f}; "
        f"cases over the truth (+1e-9): {over}"
    )


if __name__ == "__main__":
    main()
