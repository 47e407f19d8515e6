"""Outputs never overwrite a file inside an input folder (a ROS 2 bag folder, a folder of
images), even with --force: ``extract -o BAG/metadata.yaml --force`` once overwrote the
recording it read. A new file there is allowed."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SAMPLES

from urdfcal.cli import main
from urdfcal.robot.chain import load_chain
from urdfcal.simulate.recording import Recording, Topic, write_bag

PUMA = SAMPLES / "puma560.urdf"


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A small ROS 2 MCAP bag folder: joint states and a pose topic."""
    chain = load_chain(PUMA, tip="tool0")
    t = np.arange(0.0, 3.0, 0.02)
    pose = Topic(
        "/p", "geometry_msgs/msg/PoseStamped", t, np.broadcast_to(np.eye(4), (len(t), 4, 4))
    )
    recording = Recording(t=t, names=chain.names, positions=np.zeros((len(t), 6)), topics=[pose])
    return write_bag(tmp_path_factory.mktemp("rec") / "session", recording, "mcap")


def _contents(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("given", ["folder", "metadata.yaml"])
@pytest.mark.parametrize("output", ["metadata.yaml", "session.mcap"])
def test_extract_writes_nothing_inside_the_bag_folder(bag, capsys, given, output):
    before = _contents(bag)
    recording = bag if given == "folder" else bag / "metadata.yaml"
    argv = ["extract", str(PUMA), str(recording), "--pose-topic", "/p", "--tip", "tool0"]
    assert main([*argv, "-o", str(bag / output), "--force"]) == 2
    err = capsys.readouterr().err
    same = given != "folder" and output == "metadata.yaml"  # the very file given
    phrase = "is the input file" if same else f"is a file of the input folder {bag}"
    assert err.count("\n") == 1 and phrase in err, err
    assert _contents(bag) == before


def test_extract_writes_nothing_inside_the_images_folder(tmp_path, capsys):
    folder = tmp_path / "images"
    folder.mkdir()
    (folder / "img_0.png").write_bytes(b"\x89PNG original")
    joints = tmp_path / "joints.csv"
    joints.write_text("image,joint_1\nimg_0.png,0\n")
    argv = ["extract", str(PUMA), str(folder), "--joints", str(joints)]
    argv += ["--board", "charuco:7x5:0.04:0.03:DICT_5X5_100", "--tip", "tool0"]
    assert main([*argv, "-o", str(folder / "img_0.png"), "--force"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a file of the input folder" in err, err
    assert (folder / "img_0.png").read_bytes() == b"\x89PNG original"


def test_a_new_file_inside_an_input_folder_may_be_written(bag):
    """Only the folder's own files are protected: corners.csv beside the images is fine."""
    from urdfcal.errors import OutputError
    from urdfcal.output import check_output_path

    target = check_output_path(bag / "new.csv", inputs=[bag], force=True)
    assert target.name == "new.csv"
    with pytest.raises(OutputError, match="is a file of the input folder"):
        check_output_path(bag / "metadata.yaml", inputs=[bag], force=True)
