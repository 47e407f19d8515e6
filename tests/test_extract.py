"""``urdfcal extract``: real ROS 1 and ROS 2 (sqlite3, MCAP) bags written with rosbags' writers,
a simulated session (plateaus, moves, noise, clock lag, dropped messages), extract -> fit."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.conftest import SAMPLES
from urdfcal.cli import main
from urdfcal.data.extract import Thresholds, extract
from urdfcal.data.measurements import Measurements
from urdfcal.data.plateaus import _window_range, find_plateaus
from urdfcal.data.reader import read_measurements
from urdfcal.data.topics import Source
from urdfcal.data.writer import write_measurements
from urdfcal.errors import RecordingError
from urdfcal.identify.calibrate import calibrate
from urdfcal.model.spatial import transforms_from
from urdfcal.report.residuals import position_errors
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.recording import Recording, Topic, Transform, session, write_bag
from urdfcal.simulate.truth import add_point_noise, add_pose_noise, perturb_robot, random_configs

URDF = SAMPLES / "puma560.urdf"
CHAIN = load_chain(URDF, tip="tool0")
HOLD, MOVE, TRIM = 1.2, 0.6, 0.2
JOINT_HZ, MEASURE_HZ = 50.0, 30.0
TARGETS = np.array([[0.05, 0.0, 0.02], [-0.03, 0.06, 0.0], [0.0, -0.04, 0.07]])
MOCAP_T_WORLD = transforms_from(np.eye(3)[[1, 2, 0]], np.array([0.3, -0.2, 1.1]))


@dataclass
class Session:
    truth: object
    configs: np.ndarray  # (K, n) the plateaus, in order
    bag: Path
    clean: Measurements  # the same plateaus and measurement samples, averaged exactly


def _record(
    tmp: Path,
    storage: str,
    kind: str,
    *,
    plateaus: int = 12,
    seed: int = 0,
    noise: bool = True,
    lag: float = 0.0,
    drop: float = 0.0,
) -> Session:
    """Write a bag of a session on a perturbed PUMA 560 measured by ``kind`` ("pose",
    "points" or "tf"), with the instrument's clock ``lag`` s ahead, a fraction ``drop`` of
    the messages lost and (with ``drop``) 0.35 s of joint messages lost in one move."""
    rng = np.random.default_rng(seed)
    truth = perturb_robot(CHAIN, rng)
    configs = random_configs(CHAIN, plateaus, rng)
    t, q, holds = session(configs, hold_s=HOLD, move_s=MOVE, rate_hz=JOINT_HZ)
    q_noisy = q + (rng.normal(0.0, 1e-5, q.shape) if noise else 0.0)
    keep = rng.random(len(t)) >= drop
    if drop:
        keep &= ~((t > holds[3, 1] + 0.1) & (t < holds[3, 1] + 0.45))
    gripper = 0.02 + 0.01 * np.sin(t)  # another joint in the same messages
    tm, qm, _ = session(configs, hold_s=HOLD, move_s=MOVE, rate_hz=MEASURE_HZ)
    world_T_tip = truth.world_T_base @ truth.chain.fk(qm)
    kept = rng.random(len(tm)) >= drop
    topics, transforms = [], []
    if kind == "points":
        points = np.einsum("nij,kj->nki", world_T_tip[:, :3, :3], TARGETS)
        points = points + world_T_tip[:, None, :3, 3]
        values = add_point_noise(points, rng, 0.1 if noise else 0.0)
        for k in range(len(TARGETS)):
            name = f"/mocap/m{k}"
            topics.append(
                Topic(name, "geometry_msgs/msg/PointStamped", (tm + lag)[kept], values[kept, k])
            )
    else:
        values = add_pose_noise(world_T_tip, rng, 0.05 if noise else 0.0, 0.1 if noise else 0.0)
        if kind == "pose":
            topics.append(
                Topic(
                    "/mocap/tool", "geometry_msgs/msg/PoseStamped", (tm + lag)[kept], values[kept]
                )
            )
        else:  # tf: mocap -> world static, mocap -> marker moving
            transforms.append(Transform("mocap", "world", MOCAP_T_WORLD))
            transforms.append(
                Transform("mocap", "marker", MOCAP_T_WORLD @ values[kept], (tm + lag)[kept])
            )
    recording = Recording(
        t=t[keep],
        names=[*CHAIN.names, "gripper_joint"],
        positions=np.c_[q_noisy, gripper][keep],
        topics=topics,
        transforms=transforms,
        extra={"/cmd_vel": "geometry_msgs/msg/Twist"},  # a topic of another type
    )
    bag = write_bag(
        tmp / ("rec.bag" if storage == "ros1" else f"rec_{storage}"), recording, storage
    )
    # the clean rows: the true plateaus, and the same kept samples averaged over each hold
    inside = (tm[kept, None] > holds[:, 0] + TRIM) & (tm[kept, None] < holds[:, 1] - TRIM)
    weights = inside / inside.sum(axis=0)
    if kind == "points":
        mean = np.einsum("mk,mtj->ktj", weights, values[kept])
        clean = Measurements.of_rows(CHAIN.joints, configs, points=mean, target_ids=("0", "1", "2"))
    else:
        position = weights.T @ values[kept][:, :3, 3]
        rotation = [
            Rotation.from_matrix(values[kept][w > 0][:, :3, :3]).mean().as_matrix()
            for w in weights.T
        ]
        clean = Measurements.of_rows(
            CHAIN.joints, configs, poses=transforms_from(np.array(rotation), position)
        )
    return Session(truth, configs, bag, clean)


def _source(kind: str) -> list[str]:
    if kind == "pose":
        return ["--pose-topic", "/mocap/tool"]
    if kind == "points":
        return [arg for k in range(3) for arg in ("--point-topic", f"{k}=/mocap/m{k}")]
    return ["--tf", "world:marker"]


def _held_out_mm(model, targets, truth) -> float:
    """Mean 3-D error (mm) of ``model``'s measured points (tip origin, or ``targets``) on 200
    random poses of the true robot."""
    q = random_configs(CHAIN, 200, np.random.default_rng(5))
    world_T_tip = truth.world_T_base @ truth.chain.fk(q)
    if targets is None:
        data = Measurements.of_rows(CHAIN.joints, q, poses=world_T_tip)
    else:
        points = np.einsum("nij,kj->nki", world_T_tip[:, :3, :3], TARGETS)
        data = Measurements.of_rows(
            CHAIN.joints, q, points=points + world_T_tip[:, None, :3, 3], target_ids=("0", "1", "2")
        )
    return float(np.mean(position_errors(model, data, targets))) * 1e3


def _extract_cli(tmp: Path, bag: Path, *flags: str, name: str = "data.csv") -> tuple[int, Path]:
    out = tmp / name
    return main(["extract", str(URDF), str(bag), "-o", str(out), "--tip", "tool0", *flags]), out


@pytest.mark.parametrize("storage, kind", [("ros1", "tf"), ("sqlite3", "pose"), ("mcap", "points")])
def test_extract_then_fit_recovers_the_robot_as_well_as_the_clean_rows(tmp_path, storage, kind):
    rec = _record(tmp_path, storage, kind, lag=0.35, drop=0.1)
    status, out = _extract_cli(tmp_path, rec.bag, *_source(kind), "--lag", "0.35", "--quiet")
    assert status == 0
    data, _ = read_measurements(out, CHAIN.joints)
    # every plateau found, in order, none invented
    assert len(data.q) == len(rec.configs)
    assert np.abs(data.q - rec.configs).max() < 1e-4
    text = out.read_text()
    assert "# plateaus: 12 found, 12 rows" in text and "lag 0.35 s" in text
    clean_csv = tmp_path / "clean.csv"
    clean_csv.write_text(write_measurements(clean_csv, rec.clean))
    clean, _ = read_measurements(clean_csv, CHAIN.joints)
    extracted, reference = (calibrate(CHAIN, d.train, method="refine") for d in (data, clean))
    errors = [_held_out_mm(c.model, c.targets, rec.truth) for c in (extracted, reference)]
    nominal = _held_out_mm(extracted.nominal, extracted.nominal_targets, rec.truth)
    assert nominal > 2.0 and errors[0] < 0.1, (nominal, errors)
    assert errors[0] <= 1.1 * errors[1], errors


def test_noise_free_recording_is_recovered_to_machine_precision(tmp_path):
    rec = _record(tmp_path, "sqlite3", "pose", noise=False)
    result = extract(CHAIN, rec.bag, Source(pose_topic="/mocap/tool"))
    true_poses = rec.truth.world_T_base @ rec.truth.chain.fk(rec.configs)
    assert np.abs(result.data.q - rec.configs).max() < 1e-13
    assert np.abs(result.data.poses - true_poses).max() < 1e-13
    calibration = calibrate(CHAIN, result.data, method="refine")
    assert _held_out_mm(calibration.model, None, rec.truth) < 1e-6  # 1e-9 m


def test_every_pose_message_type_gives_the_same_rows(tmp_path):
    configs = random_configs(CHAIN, 3, np.random.default_rng(2))
    t, q, _ = session(configs, hold_s=HOLD, move_s=MOVE, rate_hz=JOINT_HZ)
    poses = CHAIN.fk(q)
    kinds = [
        "geometry_msgs/msg/PoseStamped",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        "geometry_msgs/msg/TransformStamped",
        "nav_msgs/msg/Odometry",
    ]
    topics = [Topic(f"/pose{k}", kind, t, poses) for k, kind in enumerate(kinds)]
    topics.append(Topic("/point", "geometry_msgs/msg/PointStamped", t, poses[:, :3, 3]))
    bag = write_bag(
        tmp_path / "b", Recording(t=t, names=CHAIN.names, positions=q, topics=topics), "mcap"
    )
    rows = [extract(CHAIN, bag, Source(pose_topic=f"/pose{k}")).data for k in range(len(kinds))]
    for data in rows:
        assert np.abs(data.poses - CHAIN.fk(configs)).max() < 1e-13
    points = [
        extract(CHAIN, bag, Source(point_topics=(("p", p),))).data.points
        for p in ("/point", "/pose0")
    ]
    assert np.abs(points[0][:, 0] - CHAIN.fk(configs)[:, :3, 3]).max() < 1e-13
    assert np.array_equal(points[0], points[1])  # a pose topic as a point: its position


def test_prismatic_and_continuous_joints_wrapping_at_pi(tmp_path):
    chain = load_chain(SAMPLES / "mixed_chain.urdf", tip="tool0")  # RRPRRR, j6 continuous
    configs = random_configs(chain, 3, np.random.default_rng(3))
    configs[:, -1] = np.pi
    t, q, _ = session(configs, hold_s=HOLD, move_s=MOVE, rate_hz=JOINT_HZ)
    noisy = q + np.random.default_rng(4).normal(0.0, 1e-5, q.shape)
    published = noisy.copy()
    published[:, -1] = np.angle(np.exp(1j * noisy[:, -1]))  # the driver wraps: ±π flips
    assert (published[:, -1] < 0).any() and (published[:, -1] > 0).any()
    pose = Topic("/p", "geometry_msgs/msg/PoseStamped", t, chain.fk(q))
    recording = Recording(t=t, names=chain.names, positions=published, topics=[pose])
    bag = write_bag(tmp_path / "b.bag", recording, "ros1")
    data = extract(chain, bag, Source(pose_topic="/p")).data
    assert len(data.q) == 3
    assert np.abs(np.exp(1j * data.q[:, -1]) - np.exp(1j * np.pi)).max() < 1e-5
    assert (np.abs(data.q[:, -1]) <= np.pi).all()
    assert np.abs(data.q[:, :-1] - configs[:, :-1]).max() < 1e-5  # the prismatic joint too


def test_a_wrong_lag_skips_and_counts_the_plateaus_whose_measurement_moves(tmp_path):
    rec = _record(tmp_path, "mcap", "pose", lag=0.5, plateaus=6)
    right = extract(
        CHAIN, rec.bag, Source(pose_topic="/mocap/tool"), thresholds=Thresholds(lag_s=0.5)
    )
    assert right.counts["rows"] == 6
    assert "# plateaus: 6 found, 6 rows; skipped: 0 with" in "\n".join(
        f"# {c}" for c in right.comments
    )
    # without --lag each window sees the end of the move before: only the first stays still
    counts = r"6 plateau\(s\) found but only 1 .* 5 with the measurement moving more than"
    with pytest.raises(RecordingError, match=counts):
        extract(CHAIN, rec.bag, Source(pose_topic="/mocap/tool"))


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory) -> Path:
    return _record(tmp_path_factory.mktemp("bag"), "sqlite3", "pose", plateaus=6).bag


def test_split_every_and_seeded_test_fraction(tmp_path, small_bag):
    source = Source(pose_topic="/mocap/tool")
    every = extract(CHAIN, small_bag, source, split_every=3).data.split
    assert every.tolist() == ["train", "train", "test"] * 2
    first = extract(CHAIN, small_bag, source, test_fraction=0.5, seed=3).data.split
    again = extract(CHAIN, small_bag, source, test_fraction=0.5, seed=3).data.split
    assert (first == again).all() and (first == "test").sum() == 3
    status, out = _extract_cli(
        tmp_path, small_bag, "--pose-topic", "/mocap/tool", "--split-every", "2"
    )
    assert status == 0
    data, _ = read_measurements(out, CHAIN.joints)
    assert data.split.tolist() == ["train", "test"] * 3
    assert "# split: rows 2, 4, ... are test (--split-every 2)" in out.read_text()


def test_a_ros2_bag_is_also_named_by_its_metadata_or_storage_file(small_bag):
    source = Source(pose_topic="/mocap/tool")
    rows = extract(CHAIN, small_bag, source).data.q
    for path in (small_bag / "metadata.yaml", next(small_bag.glob("*.db3"))):
        assert (extract(CHAIN, path, source).data.q == rows).all()


def _error(capsys, tmp, bag, *flags) -> str:
    status, out = _extract_cli(tmp, bag, *flags)
    err = capsys.readouterr().err
    assert status == 2 and not out.exists(), err
    assert err.count("\n") == 1 and err.startswith("urdfcal: error: "), err
    return err


def test_missing_topic_lists_the_topics_with_their_types(tmp_path, capsys, small_bag):
    err = _error(capsys, tmp_path, small_bag, "--pose-topic", "/vicon/tool")
    assert "no topic /vicon/tool" in err
    assert "/joint_states (sensor_msgs/msg/JointState)" in err
    assert "/mocap/tool (geometry_msgs/msg/PoseStamped)" in err
    err = _error(
        capsys, tmp_path, small_bag, "--pose-topic", "/mocap/tool", "--joints-topic", "/js"
    )
    assert "no topic /js" in err


def test_wrong_message_type_is_named(tmp_path, capsys, small_bag):
    err = _error(capsys, tmp_path, small_bag, "--pose-topic", "/cmd_vel")
    assert "topic /cmd_vel carries geometry_msgs/msg/Twist, expected geometry_msgs/msg/Pose" in err
    err = _error(capsys, tmp_path, small_bag, "--joints-topic", "/mocap/tool", "--tf", "a:b")
    assert "expected sensor_msgs/msg/JointState" in err
    err = _error(capsys, tmp_path, small_bag, "--joints-topic", "/mocap/tool", *_source("pose"))
    assert "given for two roles" in err


def test_unreadable_recordings(tmp_path, capsys):
    garbage = tmp_path / "x.bag"
    garbage.write_bytes(b"#ROSBAG V1.2\n" + bytes(range(256)) * 4)
    assert "cannot read the recording" in _error(capsys, tmp_path, garbage, "--tf", "a:b")
    folder = tmp_path / "empty_folder"
    folder.mkdir()
    assert "cannot read the recording" in _error(capsys, tmp_path, folder, "--tf", "a:b")
    assert "no such file or folder" in _error(
        capsys, tmp_path, tmp_path / "nope.bag", "--tf", "a:b"
    )
    text = tmp_path / "data.txt"
    text.write_text("x")
    assert "not a ROS 1 .bag file" in _error(capsys, tmp_path, text, "--tf", "a:b")


def _bag(tmp: Path, names, positions, t, topics=()) -> Path:
    return write_bag(
        tmp / "b.bag", Recording(t=t, names=names, positions=positions, topics=topics), "ros1"
    )


def test_no_plateau_says_how_much_the_quietest_window_moves(tmp_path, capsys):
    t = np.arange(0.0, 4.0, 0.02)
    q = 0.3 * np.sin(np.outer(t, np.arange(1, 7) * 0.5))  # always moving
    pose = Topic(
        "/p", "geometry_msgs/msg/PoseStamped", t, np.broadcast_to(np.eye(4), (len(t), 4, 4))
    )
    bag = _bag(tmp_path, CHAIN.names, q, t, [pose])
    err = _error(capsys, tmp_path, bag, "--pose-topic", "/p")
    assert "no static plateau found" in err and "the quietest window" in err
    assert "still moves joint 'joint" in err and "rad" in err


def test_a_gap_in_the_joint_messages_ends_a_plateau():
    t = np.r_[np.arange(0.0, 3.0, 0.01), np.arange(3.3, 4.5, 0.01)]  # 0.3 s lost at 3 s
    q = np.zeros((len(t), 2))
    runs = find_plateaus(t, q, np.full(2, 1e-3), still_s=1.0)  # gaps up to 0.25 s bridged
    assert runs.tolist() == [[0, 299], [300, len(t) - 1]]
    bridged = find_plateaus(t, q, np.full(2, 1e-3), still_s=1.3)  # up to 0.325 s bridged
    assert len(bridged) == 1 and bridged[0, 0] == 0 and bridged[0, 1] > 300
    sparse = np.arange(0.0, 10.0, 0.5)  # 2 Hz: no 1 s window without a gap over 0.25 s
    assert find_plateaus(sparse, np.zeros((20, 2)), np.full(2, 1e-3), still_s=1.0).size == 0
    assert find_plateaus(sparse, np.zeros((20, 2)), np.full(2, 1e-3), still_s=2.0).tolist() == [
        [0, 19]
    ]


def test_window_ranges_match_a_direct_computation():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(300, 3))
    lo = rng.integers(0, 300, 500)
    hi = np.minimum(lo + rng.integers(0, 120, 500), 299)
    direct = np.array([q[a : b + 1].max(axis=0) - q[a : b + 1].min(axis=0) for a, b in zip(lo, hi)])
    assert np.array_equal(_window_range(q, lo, hi), direct)


def test_a_chain_joint_missing_from_the_messages_is_named(tmp_path, capsys):
    t = np.arange(0.0, 3.0, 0.02)
    pose = Topic(
        "/p", "geometry_msgs/msg/PoseStamped", t, np.broadcast_to(np.eye(4), (len(t), 4, 4))
    )
    bag = _bag(tmp_path, CHAIN.names[:5], np.zeros((len(t), 5)), t, [pose])
    err = _error(capsys, tmp_path, bag, "--pose-topic", "/p")
    assert f"never name chain joint(s) {CHAIN.names[5]}" in err


def test_joint_messages_all_not_finite_are_one_line(tmp_path, capsys):
    t = np.arange(0.0, 3.0, 0.02)
    pose = Topic(
        "/p", "geometry_msgs/msg/PoseStamped", t, np.broadcast_to(np.eye(4), (len(t), 4, 4))
    )
    q = np.zeros((len(t), 6))
    q[::2, 0], q[1::2, 3] = np.nan, np.inf  # every message has one joint not finite
    bag = _bag(tmp_path, CHAIN.names, q, t, [pose])
    err = _error(capsys, tmp_path, bag, "--pose-topic", "/p")
    assert "every /joint_states message has a chain joint that is not finite" in err


def test_tf_errors_name_the_frames(tmp_path, capsys):
    rec = _record(tmp_path, "ros1", "tf", plateaus=3)
    err = _error(capsys, tmp_path, rec.bag, "--tf", "world:gripper")
    assert "no frame 'gripper'" in err and "marker" in err
    with pytest.raises(RecordingError, match="static"):
        extract(CHAIN, rec.bag, Source(tf=("world", "mocap")))


def test_bad_options_are_one_line_errors(tmp_path, capsys, small_bag):
    assert "is not ID=TOPIC" in _error(capsys, tmp_path, small_bag, "--point-topic", "/m")
    assert "is not PARENT:CHILD" in _error(capsys, tmp_path, small_bag, "--tf", "world")
    err = _error(capsys, tmp_path, small_bag, *_source("pose"), "--trim-s", "0.3")
    assert "--trim-s 0.3 must be at most a quarter of --still-s 1" in err
    err = _error(capsys, tmp_path, small_bag, "--point-topic", "a=/x", "--point-topic", "a=/y")
    assert "target id(s) a given twice" in err


# --- the batch decoder, damaged and hostile recordings, skipped messages --------------------

EXPECTED = Path(__file__).parent / "fixtures" / "extract"


@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
def test_output_is_byte_identical_to_the_per_message_reader_before(tmp_path, storage):
    """The CSVs in fixtures/extract were written by the reader before the batch decoder
    (rosbags' deserialiser on every message); the new line of skipped messages aside, the
    output is the same to the byte."""
    from urdfcal import __version__

    for kind in ("pose", "points", "tf"):
        (tmp_path / kind).mkdir()
        rec = _record(tmp_path / kind, storage, kind, plateaus=5, lag=0.35, drop=0.1, seed=7)
        status, out = _extract_cli(tmp_path / kind, rec.bag, *_source(kind), "--lag", "0.35")
        assert status == 0
        text = out.read_text()
        assert "# messages skipped: none\n" in text
        text = text.replace("# messages skipped: none\n", "")
        for value, placeholder in ((rec.bag, "<recording>"), (URDF, "<urdf>")):
            text = text.replace(str(value), placeholder)
        text = text.replace(__version__, "<version>")
        assert text == (EXPECTED / f"{storage}_{kind}.csv").read_text()


def _stamp(types, ns: int, ros1: bool, frame: str = ""):
    time = types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    header = types["std_msgs/msg/Header"]
    if ros1:
        return header(seq=7, stamp=time, frame_id=frame)
    return header(stamp=time, frame_id=frame)


def _varied_messages(types, ros1: bool, rng) -> list[tuple[str, str, object]]:
    """(topic, type, message) of every batch-decoded type, in layouts that vary: name lists
    and frame ids changing, velocities and efforts present or not, two transforms in one tf
    message, zero stamps (the record time is used), a position count unlike the names."""
    out = []
    point = types["geometry_msgs/msg/Point"]
    quaternion = types["geometry_msgs/msg/Quaternion"]
    vector = types["geometry_msgs/msg/Vector3"]
    for k in range(60):
        ns = 0 if k % 17 == 3 else 1_700_000_000_000_000_000 + k * 4_000_000
        names = ["a", "bb", "c"] if k % 3 else ["a", "bb", "c", "gripper_finger"]
        count = len(names) - (k % 29 == 5)
        vel = rng.normal(size=len(names)) if k % 2 else np.zeros(0)
        eff = rng.normal(size=len(names)) if k % 5 == 1 else np.zeros(0)
        out.append(
            (
                "/joint_states",
                "sensor_msgs/msg/JointState",
                types["sensor_msgs/msg/JointState"](
                    header=_stamp(types, ns, ros1, "base" * (k % 4)),
                    name=names,
                    position=rng.normal(size=count),
                    velocity=vel,
                    effort=eff,
                ),
            )
        )
        xyz, q = rng.normal(size=3), rng.normal(size=4)
        p = point(x=xyz[0], y=xyz[1], z=xyz[2])
        r = quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
        frame = "world" if k % 2 else "w"
        pose = types["geometry_msgs/msg/Pose"](position=p, orientation=r)
        transform = types["geometry_msgs/msg/Transform"](
            translation=vector(x=xyz[0], y=xyz[1], z=xyz[2]), rotation=r
        )
        covariance = types["geometry_msgs/msg/PoseWithCovariance"](
            pose=pose, covariance=rng.normal(size=36)
        )
        header = _stamp(types, ns, ros1, frame)
        out += [
            (
                "/pose",
                "geometry_msgs/msg/PoseStamped",
                types["geometry_msgs/msg/PoseStamped"](header=header, pose=pose),
            ),
            (
                "/point",
                "geometry_msgs/msg/PointStamped",
                types["geometry_msgs/msg/PointStamped"](header=header, point=p),
            ),
            (
                "/covariance",
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                types["geometry_msgs/msg/PoseWithCovarianceStamped"](
                    header=header, pose=covariance
                ),
            ),
        ]
        stamped = types["geometry_msgs/msg/TransformStamped"]
        transforms = [
            stamped(header=header, child_frame_id=f"marker{k % 3}", transform=transform),
            stamped(
                header=_stamp(types, ns + 1, ros1, "mocap"), child_frame_id="m", transform=transform
            ),
        ][: 1 + k % 2]
        out.append(
            (
                "/tf",
                "tf2_msgs/msg/TFMessage",
                types["tf2_msgs/msg/TFMessage"](transforms=transforms),
            )
        )
        out.append(("/transform", "geometry_msgs/msg/TransformStamped", transforms[0]))
        twist = types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](
                linear=vector(x=q[0], y=q[1], z=q[2]), angular=vector(x=q[3], y=0.5, z=1.5)
            ),
            covariance=rng.normal(size=36),
        )
        odometry = types["nav_msgs/msg/Odometry"](
            header=header, child_frame_id="tip" * (k % 3), pose=covariance, twist=twist
        )
        out.append(("/odometry", "nav_msgs/msg/Odometry", odometry))
    return out


def _write_messages(path: Path, storage: str, build) -> Path:
    """A bag of the messages ``build(types, ros1)`` gives as (topic, type, message), each
    recorded 1 ns after the one before."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ros1 = storage == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        store.register(
            get_types_from_msg(
                "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
            )
        )
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    serialise = store.serialize_ros1 if ros1 else store.serialize_cdr
    with writer:
        links = {}
        for k, (topic, msgtype, message) in enumerate(build(store.types, ros1)):
            if topic not in links:
                links[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(links[topic], 1_700_000_000_000_000_000 + k, serialise(message, msgtype))
    return path


def _sample_rows(decoded) -> list[tuple]:
    """(message index, stamp ns, frames, x, y, z, qx, qy, qz, qw) of every sample, in order."""
    out = []
    for s in decoded.samples:
        for n, i in enumerate(s.index):
            frames = s.frames[n] if s.frames else None
            out.append((int(i), int(s.ns[n]), frames, *s.xyz[n], *s.xyzw[n]))
    return sorted(out, key=lambda row: (row[0], row[1]))


@pytest.mark.parametrize("storage", ["ros1", "sqlite3", "mcap"])
def test_batch_decoder_matches_rosbags_deserialiser_message_by_message(tmp_path, storage):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from urdfcal.data.bagdecode import BatchDecoder, is_standard

    rng = np.random.default_rng(0)
    bag = _write_messages(
        tmp_path / ("b.bag" if storage == "ros1" else "b"),
        storage,
        lambda types, ros1: _varied_messages(types, ros1, rng),
    )
    with AnyReader([bag], default_typestore=get_typestore(Stores.LATEST)) as reader:
        ros1 = not reader.is2
        for connection in reader.connections:
            raws = [raw for _, _, raw in reader.messages(connections=[connection])]

            def deserialise(raw, kind=connection.msgtype):
                return reader.deserialize(raw, kind)

            assert is_standard(reader.typestore, connection.msgtype, ros1)
            batch = BatchDecoder(connection.msgtype, ros1, deserialise, True).decode(raws, 0)
            each = BatchDecoder(connection.msgtype, ros1, deserialise, False).decode(raws, 0)
            assert batch.deserialised == 0 and each.deserialised == len(raws)
            assert batch.mismatched == each.mismatched
            if connection.msgtype == "sensor_msgs/msg/JointState":
                assert sum(batch.mismatched.values()) == 2  # messages 5 and 34
                assert len(batch.joints) < len(raws) / 2 and len(each.joints) == len(raws) - 2
                fast = {
                    int(i): (j.names, j.ns[n], j.positions[n])
                    for j in batch.joints
                    for n, i in enumerate(j.index)
                }
                slow = {int(j.index[0]): (j.names, j.ns[0], j.positions[0]) for j in each.joints}
                assert fast.keys() == slow.keys()
                for i in slow:
                    assert fast[i][:2] == slow[i][:2]
                    assert np.array_equal(fast[i][2], slow[i][2])
                continue

            fast, slow = _sample_rows(batch), _sample_rows(each)
            assert len(fast) == len(slow) >= len(raws)
            # equal to the bit (NaN, for a point's quaternion, in the same places)
            assert np.array_equal(
                np.array([r[3:] for r in fast]), np.array([r[3:] for r in slow]), equal_nan=True
            )
            assert [r[:3] for r in fast] == [r[:3] for r in slow]


def _plain(
    tmp: Path, storage: str, *, compress: bool = False, plateaus: int = 8, edit=None
) -> Path:
    """A recording of ``plateaus`` stops measured by /p (PoseStamped); ``edit(t, q, poses)``
    may change the samples before they are written."""
    configs = random_configs(CHAIN, plateaus, np.random.default_rng(1))
    t, q, _ = session(configs, hold_s=HOLD, move_s=MOVE, rate_hz=JOINT_HZ)
    names = list(CHAIN.names)
    poses = CHAIN.fk(q)
    if edit is not None:
        edit(t, q, poses)
    recording = Recording(
        t=t,
        names=names,
        positions=q,
        topics=[Topic("/p", "geometry_msgs/msg/PoseStamped", t, poses)],
    )
    name = "r.bag" if storage == "ros1" else f"r_{storage}"
    return write_bag(tmp / name, recording, storage, compress=compress)


def _storage_file(bag: Path) -> Path:
    return bag if bag.is_file() else next(f for f in bag.iterdir() if f.suffix in (".mcap", ".db3"))


def _ros1_chunks(bag: Path) -> list[tuple[int, int]]:
    """(record start, data start) of each chunk of a ROS 1 bag."""
    from rosbags.rosbag1 import Reader

    with Reader(bag) as reader:
        return sorted((pos, chunk.datapos) for pos, chunk in reader.chunks.items())


def _edit_bytes(path: Path, start: int, new: bytes) -> None:
    data = bytearray(path.read_bytes())
    data[start : start + len(new)] = new
    path.write_bytes(bytes(data))


def test_damaged_chunks_are_one_line_errors(tmp_path, capsys):
    pose = ("--pose-topic", "/p")
    bag = _plain(tmp_path, "ros1", plateaus=3)
    (pos, datapos), *_ = _ros1_chunks(bag)
    original = bag.read_bytes()
    _edit_bytes(bag, pos, bytes(datapos - pos + 200))  # the chunk's record header zeroed
    assert "cannot read" in _error(capsys, tmp_path, bag, *pose)
    bag.write_bytes(original)
    _edit_bytes(bag, datapos - 4, (2**31).to_bytes(4, "little"))  # its length set to 2^31
    assert "cannot read the recording" in _error(capsys, tmp_path, bag, *pose)
    for storage in ("ros1", "mcap"):  # lz4 and zstd chunks with bytes flipped
        (tmp_path / storage).mkdir()
        packed = _storage_file(_plain(tmp_path / storage, storage, compress=True, plateaus=3))
        data = bytearray(packed.read_bytes())
        for k in range(len(data) // 3, len(data) // 3 + 64, 4):
            data[k] ^= 0xA5
        packed.write_bytes(bytes(data))
        err = _error(capsys, tmp_path, packed.parent if storage == "mcap" else packed, *pose)
        assert "cannot read" in err or "damaged or ends early" in err


def test_messages_missing_against_the_index_are_an_error_or_a_loud_warning(tmp_path, capsys):
    bag = _plain(tmp_path, "mcap")
    mcap = _storage_file(bag)
    size = mcap.stat().st_size
    _edit_bytes(mcap, size // 2, bytes(size // 20))  # 5 % zeroed: chunks lose messages
    err = _error(capsys, tmp_path, bag, "--pose-topic", "/p")
    assert "damaged or ends early" in err and "/joint_states 384 of 690, /p 384 of 690" in err
    assert "--allow-partial" in err
    status, out = _extract_cli(tmp_path, bag, "--pose-topic", "/p", "--allow-partial")
    err = capsys.readouterr().err
    assert status == 0 and "warning: PARTIAL RECORDING" in err and "384 of 690" in err
    text = out.read_text()
    assert "# PARTIAL RECORDING (--allow-partial): the recording is damaged" in text
    assert "# plateaus: 4 found, 4 rows" in text


def test_device_files_and_fifos_are_refused(tmp_path, capsys):
    import os

    device = tmp_path / "zero.bag"
    device.symlink_to("/dev/zero")
    assert "is not a regular file" in _error(capsys, tmp_path, device, "--pose-topic", "/p")
    fifo = tmp_path / "pipe.bag"
    os.mkfifo(fifo)
    assert "is not a regular file" in _error(capsys, tmp_path, fifo, "--pose-topic", "/p")
    folder = tmp_path / "ros2"
    folder.mkdir()
    (folder / "metadata.yaml").symlink_to("/dev/zero")
    assert "is not a regular file" in _error(capsys, tmp_path, folder, "--pose-topic", "/p")
    bag = _plain(tmp_path, "sqlite3", plateaus=2)
    storage = _storage_file(bag)
    storage.rename(bag / "data.bin")
    os.mkfifo(storage)  # where metadata.yaml points
    assert "is not a regular file" in _error(capsys, tmp_path, bag, "--pose-topic", "/p")


def test_skipped_messages_are_counted_and_reported(tmp_path, capsys):
    def spoil(t, q, poses):
        q[70, 2] = np.nan  # in the first move (samples 60-89)
        q[40:43, 0] = np.inf  # inside the first stop: its mean is of the other samples
        poses[21, 0, 3] = np.nan

    clean = _plain(tmp_path, "ros1", plateaus=3)
    (tmp_path / "spoilt").mkdir()
    spoilt = _plain(tmp_path / "spoilt", "ros1", plateaus=3, edit=spoil)
    configs = random_configs(CHAIN, 3, np.random.default_rng(1))
    poses = CHAIN.fk(session(configs, hold_s=HOLD, move_s=MOVE, rate_hz=JOINT_HZ)[1])
    data = spoilt.read_bytes()
    for k, value in ((75, 0.0), (80, np.nan)):  # a zero and a NaN quaternion, in the bytes
        quaternion = np.array(Rotation.from_matrix(poses[k, :3, :3]).as_quat()).tobytes()
        assert data.count(quaternion) == 1
        data = data.replace(quaternion, np.full(4, value).tobytes())
    spoilt.write_bytes(data)
    source = Source(pose_topic="/p")
    result = extract(CHAIN, spoilt, source)
    assert result.skipped == {
        "/joint_states: a chain joint not finite": 4,
        "/p: position or quaternion not finite, or a zero quaternion": 3,
    }
    assert result.counts["messages_skipped"] == 7
    assert np.abs(result.data.q - extract(CHAIN, clean, source).data.q).max() < 1e-3
    status, out = _extract_cli(tmp_path, spoilt, "--pose-topic", "/p")
    err = capsys.readouterr().err
    assert status == 0 and "warning: 7 message(s) skipped: 4 (/joint_states: a chain" in err
    assert (
        "# messages skipped: 4 (/joint_states: a chain joint not finite), 3 (/p: "
        in out.read_text()
    )


def test_progress_counts_against_the_total_of_the_index(small_bag):
    calls = []
    extract(CHAIN, small_bag, Source(pose_topic="/mocap/tool"), progress=lambda *a: calls.append(a))
    from rosbags.highlevel import AnyReader

    with AnyReader([small_bag]) as reader:
        total = sum(reader.topics[t].msgcount for t in ("/joint_states", "/mocap/tool"))
    assert calls[-1] == (total, total)


def test_compressed_chunks_read_alike_and_inflate_to_their_declared_size_at_most(tmp_path, capsys):
    source = Source(pose_topic="/p")
    rows = extract(CHAIN, _plain(tmp_path, "ros1", plateaus=3), source).data.q
    for storage in ("ros1", "mcap"):
        (tmp_path / storage).mkdir()
        packed = _plain(tmp_path / storage, storage, compress=True, plateaus=3)
        assert np.array_equal(extract(CHAIN, packed, source).data.q, rows)
    bag = tmp_path / "ros1" / "r.bag"
    pos, _ = _ros1_chunks(bag)[0]
    data = bag.read_bytes()
    at = data.index(b"size=", pos) + 5
    declared = int.from_bytes(data[at : at + 4], "little")
    _edit_bytes(bag, at, (declared // 2).to_bytes(4, "little"))  # it inflates to twice that
    err = _error(capsys, tmp_path, bag, "--pose-topic", "/p")
    assert f"inflates to other than its declared {declared // 2} bytes" in err


def test_joint_messages_of_another_publisher_or_the_wrong_length_are_counted(tmp_path):
    configs = random_configs(CHAIN, 3, np.random.default_rng(1))
    t, q, _ = session(configs, hold_s=HOLD, move_s=MOVE, rate_hz=JOINT_HZ)
    poses = CHAIN.fk(q)

    def build(types, ros1):
        out = []
        for k, (time, row, pose) in enumerate(zip(t, q, poses, strict=True)):
            ns = 1_700_000_000_000_000_000 + int(round(time * 1e9))
            names, positions = list(CHAIN.names), row
            if k % 10 == 3:  # another publisher: the gripper alone
                names, positions = ["gripper_joint"], row[:1]
            elif k % 10 == 6:  # one position short
                positions = row[:-1]
            state = types["sensor_msgs/msg/JointState"](
                header=_stamp(types, ns, ros1),
                name=names,
                position=positions,
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
            x, y, z, w = Rotation.from_matrix(pose[:3, :3]).as_quat()
            body = types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=pose[0, 3], y=pose[1, 3], z=pose[2, 3]),
                orientation=types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
            )
            measured = types["geometry_msgs/msg/PoseStamped"](
                header=_stamp(types, ns, ros1, "world"), pose=body
            )
            out += [
                ("/joint_states", "sensor_msgs/msg/JointState", state),
                ("/p", "geometry_msgs/msg/PoseStamped", measured),
            ]
        return out

    bag = _write_messages(tmp_path / "j.bag", "ros1", build)
    result = extract(CHAIN, bag, Source(pose_topic="/p"))
    count = len(t) // 10 + (len(t) % 10 > 3), len(t) // 10 + (len(t) % 10 > 6)
    assert result.skipped == {
        "/joint_states: position count unlike the name count": count[1],
        "/joint_states: not naming every chain joint": count[0],
    }
    assert np.abs(result.data.q - configs).max() < 1e-12


def test_chunks_inflate_to_their_declared_size_plus_one_byte_at_most():
    import bz2

    import lz4.frame
    from rosbags.rosbag2 import storage_mcap

    from urdfcal.data.bag_files import bounded_mcap_chunks, inflate_at_most

    bomb = bytes(10**7)  # 10 MB of zeros, a few kB packed
    try:
        from compression import zstd
    except ImportError:
        from backports import zstd
    packed = {
        "lz4": lz4.frame.compress(bomb),
        "bz2": bz2.compress(bomb),
        "zstd": zstd.compress(bomb),
    }
    for kind, data in packed.items():
        assert inflate_at_most(kind, 1001, data) == bytes(1001)
    before = dict(storage_mcap.DECOMPRESSORS)
    with bounded_mcap_chunks():
        with pytest.raises(Exception, match="expected 1000 bytes, got 1001"):
            storage_mcap.decompress(packed["zstd"], "zstd", 1000, 0)
    assert storage_mcap.DECOMPRESSORS == before


def test_a_name_that_is_not_utf8_goes_to_rosbags_which_rejects_it():
    from rosbags.highlevel import AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    from urdfcal.data.bagdecode import BatchDecoder

    store = get_typestore(Stores.ROS2_HUMBLE)
    kind = "sensor_msgs/msg/JointState"
    message = store.types[kind](
        header=_stamp(store.types, 5, False),
        name=["j\u00e9"],
        position=np.ones(1),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )
    good = bytes(store.serialize_cdr(message, kind))
    bad = good.replace("é".encode(), b"\xff\xfe")

    def deserialise(raw):
        try:
            return store.deserialize_cdr(raw, kind)
        except Exception as err:
            raise AnyReaderError(str(err)) from None

    decoded = BatchDecoder(kind, False, deserialise, True).decode([good, good], 0)
    assert decoded.deserialised == 0 and decoded.joints[0].names == ("j\u00e9",)
    with pytest.raises(AnyReaderError):
        BatchDecoder(kind, False, deserialise, True).decode([bad, good], 0)
    decoded = BatchDecoder(kind, False, deserialise, True, skip_bad=True).decode([bad, good], 0)
    assert decoded.undecodable == 1 and decoded.joints[0].index.tolist() == [1]
