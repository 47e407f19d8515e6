"""Tests of urdfcal.output: checks before writing, atomic replacement, cleanup, and no
write redirected by a file swapped in at the temporary name."""

from __future__ import annotations

import errno
import json
import math
import os
from pathlib import Path

import pytest

from tests.conftest import SAMPLES
from urdfcal import output
from urdfcal.cli import main
from urdfcal.errors import OutputError
from urdfcal.output import (
    atomic_output,
    atomic_write_bytes,
    atomic_write_text,
    check_output_path,
    strict_json,
)


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_check_returns_real_path_of_new_file(tmp_path: Path) -> None:
    assert check_output_path(tmp_path / "out.urdf") == (tmp_path / "out.urdf").resolve()


def test_check_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match=r"output folder .*nowhere does not exist: create it"):
        check_output_path(tmp_path / "nowhere" / "out.urdf")


def test_check_parent_is_a_file(tmp_path: Path) -> None:
    (tmp_path / "robot.urdf").write_text("<robot/>")
    with pytest.raises(OutputError, match=r"robot\.urdf is not a folder"):
        check_output_path(tmp_path / "robot.urdf" / "out.urdf")


def test_check_folder_not_writable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    with pytest.raises(OutputError, match=r"output folder .* is not writable: choose another"):
        check_output_path(tmp_path / "out.urdf")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_check_folder_not_writable_really(tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir(mode=0o555)
    with pytest.raises(OutputError, match="is not writable"):
        check_output_path(folder / "out.urdf")


@pytest.mark.parametrize("name", ["", "sub", "new/"])
def test_check_path_is_a_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    with pytest.raises(OutputError, match=r"is (a folder: give a file name|empty)"):
        check_output_path(name)


def test_check_existing_needs_force(tmp_path: Path) -> None:
    out = tmp_path / "out.urdf"
    out.write_text("old")
    with pytest.raises(OutputError, match=r"out\.urdf exists: pass --force to overwrite"):
        check_output_path(out)
    assert check_output_path(out, force=True) == out.resolve()
    assert out.read_text() == "old"


def test_check_dangling_symlink_counts_as_existing(tmp_path: Path) -> None:
    (tmp_path / "link.urdf").symlink_to(tmp_path / "missing.urdf")
    with pytest.raises(OutputError, match="exists: pass --force"):
        check_output_path(tmp_path / "link.urdf")


def test_check_not_a_regular_file(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(OutputError, match="fifo is not a regular file"):
        check_output_path(tmp_path / "fifo", force=True)


def test_check_same_file_as_input(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    src = tmp_path / "robot.urdf"
    src.write_text("<robot/>")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "link.urdf").symlink_to(src)
    os.link(src, tmp_path / "hard.urdf")
    (tmp_path / "dirlink").symlink_to(tmp_path)
    for out in [
        "robot.urdf",
        src,
        "link.urdf",
        "hard.urdf",
        "dirlink/robot.urdf",
        "x/../robot.urdf",
    ]:
        with pytest.raises(OutputError, match=r"is the input file robot\.urdf: choose another"):
            check_output_path(out, inputs=["data.csv", "robot.urdf"], force=True)


def test_check_same_file_as_missing_input(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match="is the input file"):
        check_output_path(tmp_path / "a.csv", inputs=[tmp_path / "sub" / ".." / "a.csv"])


def test_write_bytes_and_text(tmp_path: Path) -> None:
    out = tmp_path / "out.txt"
    assert atomic_write_bytes(out, b"\x00\xff") == out.resolve()
    assert out.read_bytes() == b"\x00\xff"
    atomic_write_text(out, "é\r\n", force=True)
    assert out.read_bytes() == "é\r\n".encode()
    assert _listing(tmp_path) == ["out.txt"]


def test_write_mode_follows_umask(tmp_path: Path) -> None:
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "out.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "out.txt").stat().st_mode & 0o777 == 0o640


def test_symlink_is_replaced_not_written_through(tmp_path: Path) -> None:
    (tmp_path / "real.urdf").write_text("old")
    (tmp_path / "link.urdf").symlink_to("real.urdf")
    assert atomic_write_text(tmp_path / "link.urdf", "new", force=True) == tmp_path / "link.urdf"
    assert not (tmp_path / "link.urdf").is_symlink()
    assert (tmp_path / "link.urdf").read_text() == "new"
    assert (tmp_path / "real.urdf").read_text() == "old"


def test_failed_write_keeps_existing_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out.urdf"
    out.write_text("old")

    def disk_full(fd: int, data: bytes) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "write", disk_full)
    with pytest.raises(OutputError, match=r"cannot write .*out\.urdf: No space left on device"):
        atomic_write_bytes(out, b"new", force=True)
    assert out.read_text() == "old"
    assert _listing(tmp_path) == ["out.urdf"]


def test_atomic_output_temporary_file(tmp_path: Path) -> None:
    out = tmp_path / "plot.png"
    with atomic_output(out, suffix=".png") as tmp:
        assert tmp.path.parent == out.resolve().parent
        assert tmp.path.name.startswith(".plot.png.") and tmp.path.name.endswith(".tmp.png")
        assert tmp.path.exists() and not out.exists()
        tmp.write_bytes(b"png")
    assert out.read_bytes() == b"png"
    assert _listing(tmp_path) == ["plot.png"]


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_atomic_output_exception_removes_temporary(tmp_path: Path, error: type) -> None:
    out = tmp_path / "out.urdf"
    out.write_text("old")
    with pytest.raises(error), atomic_output(out, force=True) as tmp:
        tmp.write_text("partial")
        raise error()
    assert not tmp.path.exists()
    assert out.read_text() == "old"
    assert _listing(tmp_path) == ["out.urdf"]


def test_atomic_output_refuses_file_created_meanwhile(tmp_path: Path) -> None:
    out = tmp_path / "out.urdf"
    with pytest.raises(OutputError, match="exists: pass --force"), atomic_output(out) as tmp:
        tmp.write_text("new")
        out.write_text("someone else's")
    assert out.read_text() == "someone else's"
    assert _listing(tmp_path) == ["out.urdf"]


def test_atomic_output_checks_before_writing(tmp_path: Path) -> None:
    out = tmp_path / "out.urdf"
    out.write_text("old")
    with pytest.raises(OutputError, match="exists"), atomic_output(out):
        pytest.fail("the body must not run")
    assert _listing(tmp_path) == ["out.urdf"]


def swap_in_symlink(monkeypatch: pytest.MonkeyPatch, victim: Path, *, names: str = "") -> list:
    """Make every new temporary file (whose name contains `names`) a symlink to `victim`
    just after it is created, as another user of the folder could; return the swapped."""
    create, swapped = output._create_temporary, []

    def create_and_swap(target: Path, suffix: str) -> output.TemporaryOutput:
        tmp = create(target, suffix)
        if names in tmp.path.name:
            tmp.path.unlink()
            tmp.path.symlink_to(victim)
            swapped.append(tmp.path)
        return tmp

    monkeypatch.setattr(output, "_create_temporary", create_and_swap)
    return swapped


@pytest.mark.parametrize("force", [False, True])
def test_symlink_swapped_in_at_the_temporary_cannot_redirect_the_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, force: bool
) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    swapped = swap_in_symlink(monkeypatch, victim)
    pattern = r"temporary file .* was replaced .*/out\.txt was not written"
    with pytest.raises(OutputError, match=pattern):
        atomic_write_text(tmp_path / "out.txt", "hostile", force=force)
    assert swapped and victim.read_text() == "precious"
    assert not (tmp_path / "out.txt").exists()
    assert sorted(_listing(tmp_path)) == sorted([victim.name, swapped[0].name])  # theirs, kept


def test_swap_between_check_and_rename_leaves_no_output(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A swap just after the last check moves the intruder to the output name: it is
    removed again and the write is an error (the victim is never written)."""
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    real_replace = os.replace

    def swap_then_replace(src, dst) -> None:
        os.unlink(src)
        os.symlink(victim, src)
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", swap_then_replace)
    (tmp_path / "out.txt").write_text("old")
    with pytest.raises(OutputError, match="was replaced by another file"):
        atomic_write_text(tmp_path / "out.txt", "new", force=True)
    assert victim.read_text() == "precious"
    assert _listing(tmp_path) == ["victim.txt"]


def test_write_goes_through_the_creating_descriptor(tmp_path: Path) -> None:
    """Writes go to the file created with O_EXCL even after its name was taken away."""
    with pytest.raises(OutputError, match="was replaced"):
        with atomic_output(tmp_path / "out.bin") as tmp:
            os.rename(tmp.path, tmp_path / "moved")  # the file keeps its inode
            tmp.write_bytes(b"\x00data")
    assert (tmp_path / "moved").read_bytes() == b"\x00data"
    assert _listing(tmp_path) == ["moved"]


def test_fit_plot_through_a_swapped_symlink_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys, draw_once
) -> None:
    plot = "fit.html"
    urdf, data = SAMPLES / "puma560.urdf", tmp_path / "data.csv"
    assert main(["simulate", str(urdf), "-o", str(data), "--random", "30"]) == 0
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    swapped = swap_in_symlink(monkeypatch, victim, names=f".{plot}.")
    capsys.readouterr()
    args = ["fit", str(urdf), str(data), "-o", str(tmp_path / "cal.urdf"), "--quiet"]
    assert main([*args, "--report", str(tmp_path / "r.json"), "--plot", str(tmp_path / plot)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "was replaced by another file" in err, err
    assert len(swapped) == 1 and victim.read_text() == "precious"
    assert sorted(_listing(tmp_path)) == sorted(["data.csv", "victim.txt", swapped[0].name])


def strict_loads(text: str):
    """json.loads that refuses NaN, Infinity and -Infinity, as strict JSON parsers do."""

    def refuse(name: str):
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_strict_json_writes_null_and_says_what_it_was() -> None:
    document = {"a": [1.5, math.nan], "b": {"c/d": -math.inf, "e~": math.inf, "n": None}, "k": 2}
    text = strict_json(document)
    assert text.endswith("}\n")
    with pytest.raises(ValueError, match="not strict JSON"):
        strict_loads(json.dumps(document))  # what json.dumps alone writes
    parsed = strict_loads(text)
    assert parsed["a"] == [1.5, None] and parsed["b"] == {"c/d": None, "e~": None, "n": None}
    assert parsed["non_finite"] == {"/a/1": "NaN", "/b/c~1d": "-Infinity", "/b/e~0": "Infinity"}
    assert document["a"][1] != document["a"][1]  # the document itself is left as it was
    assert strict_loads(strict_json({"x": [1.0, 2]}, indent=None)) == {"x": [1.0, 2]}


def test_strict_json_never_hides_a_key_clash() -> None:
    with pytest.raises(ValueError, match="already has a top-level 'non_finite' key"):
        strict_json({"non_finite": {}, "v": math.nan})


FITS = {  # simulate options, fit options: pose, targets, plane contact and camera fits
    "pose, compliance screened to -inf": (["--random", "60", "--seed", "3"], []),
    "plane contact": (["--kind", "plane", "--planes", "4", "--rows", "40"], []),
    "camera, full model": (["--kind", "camera", "--noise-mm", "0.05"], ["--model", "full"]),
}


@pytest.mark.parametrize("case", FITS)
def test_fit_reports_are_strict_json(case: str, tmp_path: Path, capsys, draw_once) -> None:
    simulate, fit = FITS[case]
    urdf, data, report = SAMPLES / "puma560.urdf", tmp_path / "data.csv", tmp_path / "r.json"
    assert main(["simulate", str(urdf), "-o", str(data), *simulate]) == 0
    if "camera" in case:
        fit = [*fit, "--pose-of", "world-in-tip", "--measured-frame", "estimate"]
    args = ["fit", str(urdf), str(data), "-o", str(tmp_path / "c.urdf"), "--report", str(report)]
    if case.startswith("pose"):  # the 3-D view's data are parsed with JSON.parse
        fit = [*fit, "--plot", str(tmp_path / "p.html")]
    assert main([*args, "--quiet", *fit]) == 0
    parsed = strict_loads(report.read_text())
    for pointer, what in parsed.get("non_finite", {}).items():
        assert what in ("NaN", "Infinity", "-Infinity")
        value = parsed
        for key in pointer.split("/")[1:]:
            value = value[int(key) if isinstance(value, list) else key]
        assert value is None, pointer
    if parsed["model"]["compliance"].get("bic_gain", 0.0) is None:
        assert parsed["non_finite"]["/model/compliance/bic_gain"] == "-Infinity"
    if case.startswith("pose"):
        page = (tmp_path / "p.html").read_text()
        strict_loads(page.split('id="v3d-data">')[1].split("</script>")[0])


def test_diff_json_is_strict(tmp_path: Path, capsys) -> None:
    urdf, out = SAMPLES / "puma560.urdf", tmp_path / "d.json"
    true_urdf = tmp_path / "true.urdf"
    args = ["simulate", str(urdf), "-o", str(tmp_path / "s.csv"), "--true-urdf", str(true_urdf)]
    assert main([*args, "--random", "10"]) == 0
    assert main(["diff", str(urdf), str(true_urdf), "--samples", "5", "--json", str(out)]) == 0
    assert isinstance(strict_loads(out.read_text()), dict)
