"""The README's `sh` blocks of the camera, several-tip, observer and contact sections, run
as printed: each `urdfcal` command through the CLI's ``main`` (slow: a dozen fits and
plans), from a folder where ``sample_robots`` and ``tests`` are the repository's (the
commands' relative paths), so that their outputs stay out of the checkout."""

from __future__ import annotations

import os
import re
import shlex

import pytest

from tests.conftest import ROOT
from urdfcal.cli import main

SECTIONS = (
    "## A camera on the tip (eye-in-hand)",
    "## Several tips in one fit (`--tip A --tip B`)",
    "## A camera on another chain (`--observer`)",
    "### One camera, several tips (`--observer LINK --tip A --tip B`)",
    "### Plane contact and fixed points",
)


def _commands(heading: str) -> list[str]:
    """The shell lines of the first `sh` block under ``heading``, continuations joined and
    comments dropped."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("\n" + heading + "\n", 1)[1]
    block = re.search(r"```sh\n(.*?)```", section, re.S).group(1)
    lines = block.replace("\\\n", " ").splitlines()
    return [shlex.split(line, comments=True) for line in lines if line.strip()]


@pytest.mark.slow
@pytest.mark.parametrize("heading", SECTIONS)
def test_the_commands_run_as_printed(heading, tmp_path, monkeypatch, capsys):
    for folder in ("sample_robots", "tests"):
        (tmp_path / folder).symlink_to(ROOT / folder)
    monkeypatch.chdir(tmp_path)
    commands = _commands(heading)
    assert commands and all(c[0] in ("urdfcal", "mkdir") for c in commands)
    for command in commands:
        if command[0] == "mkdir":
            os.makedirs(command[-1], exist_ok=True)
            continue
        os.makedirs("build", exist_ok=True)  # the README's outputs go to build/ (make demo's)
        assert main(command[1:]) == 0, (command, capsys.readouterr().err)
