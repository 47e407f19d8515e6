"""Shared fixtures: the bundled sample robots and the real-robot URDF fixtures; one BLAS
thread for the whole session."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_robots"
FIXTURES = ROOT / "tests" / "fixtures"
SHARED = ROOT.parent / "shared"

#: The sample robots of two chains (an observer link watching a tip link, issue 20): their
#: own tests (tests/test_observer*.py), not the single chains' base -> tool0.
OBSERVER_SAMPLES = ("mobile_manipulator",)
#: (URDF path, base, tip) of every robot the tests calibrate.
ROBOTS = {
    **{
        p.stem: (p, None, "tool0")
        for p in sorted(SAMPLES.glob("*.urdf"))
        if p.stem not in OBSERVER_SAMPLES
    },
    "ur5": (FIXTURES / "ur5_robot.urdf", "base_link", "tool0"),
    "panda": (FIXTURES / "panda.urdf", "panda_link0", "panda_hand_tcp"),
    "iiwa": (FIXTURES / "kuka_iiwa_model.urdf", "lbr_iiwa_link_0", "lbr_iiwa_link_7"),
}


@pytest.fixture(scope="session", autouse=True)
def one_blas_thread():
    """One BLAS thread in every test, as every command run has (urdfcal.threads): the
    suite runs on as many workers as cores, and a second BLAS thread per worker only spins
    against the other worker (it made the library-level fits 2-8x dearer in CPU time).
    tests/test_threads.py sets its own limits inside."""
    from urdfcal.threads import BlasThreads

    with BlasThreads():  # the CLI's own, nested in it, reuse its library scan
        yield


def robot_ids() -> list[str]:
    return sorted(ROBOTS)


@pytest.fixture(params=robot_ids())
def robot(request):
    """(name, Chain) of each sample robot."""
    from urdfcal.robot.chain import load_chain

    path, base, tip = ROBOTS[request.param]
    return request.param, load_chain(path, base=base, tip=tip)


_PNG: list[bytes] = []


def _a_real_png() -> bytes:
    """A real PNG of over 20 kB, drawn once per session by matplotlib's Agg canvas from a
    small noise image (cheap: no axes, no layout)."""
    if not _PNG:
        import io

        import numpy as np
        from matplotlib.figure import Figure

        figure = Figure(figsize=(2, 2), dpi=100)
        figure.figimage(np.random.default_rng(0).random((200, 200, 3)))
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png")
        _PNG.append(buffer.getvalue())
    return _PNG[0]


@pytest.fixture
def draw_once(monkeypatch):
    """matplotlib's Figure.savefig writes one fixed real PNG (:func:`_a_real_png`) instead
    of drawing the figure: for tests of what surrounds the drawing (files, refusals, write
    errors, the HTML page, the 3-D view, a variant's figure built but not rasterised), not
    of the figure itself, which tests/test_plots.py draws for real for pose and target data.
    Returns the bytes written."""
    from matplotlib.figure import Figure

    png = _a_real_png()

    def savefig(self, fname, *args, **kwargs):
        assert kwargs.get("format", "png") == "png"
        if hasattr(fname, "write"):
            fname.write(png)
        else:
            Path(fname).write_bytes(png)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return png


def assert_refused(capsys, refusals, output: Path) -> None:
    """Each (argv, message) of ``refusals`` exits 2 from the CLI with one stderr line that
    holds ``message``, and ``output`` is not written."""
    from urdfcal.cli import main

    for argv, message in refusals:
        output.unlink(missing_ok=True)
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err, err
        assert not output.exists()


def central_differences(residuals, theta, step: float = 1e-7):
    """(m, P) central-difference Jacobian of ``residuals(theta)`` (m,) at ``theta`` (P,)."""
    import numpy as np

    columns = []
    for k in range(len(theta)):
        d = np.zeros(len(theta))
        d[k] = step
        columns.append((residuals(theta + d) - residuals(theta - d)) / (2.0 * step))
    return np.stack(columns, axis=1)
