"""examples/tutorial.py, run as a user runs it (python3 examples/tutorial.py OUT), on one rank and on two: it
ends without error, draws its figure, and prints numbers that agree with the documents they come from."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
from conftest import REPO, run_python

TUTORIAL = "examples/tutorial.py"
NUMBER = r"([-+0-9.e]+)"
# the thesis ball's finite element contact against Hertz: -1.95 % in the mesh limit, -1.87 % at 160 um
# (tests/test_api.py argues the 0.4 % spread)
CONTACT_TIME_OFFSET, CONTACT_TIME_SPREAD = -1.95, 0.4


def _number(pattern: str, text: str) -> list[float]:
    found = re.search(pattern.replace("NUM", NUMBER), text)
    assert found, f"no line matching {pattern!r} in:\n{text}"
    return [float(g) for g in found.groups()]


def _docs_row(label: str) -> list[float]:
    """The numbers of the docs/plasticity.md mesh table row `label` ("P1, 160 um"): restitution, dent (um),
    plastic work (J), wall (s)."""
    for line in (REPO / "docs" / "plasticity.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] == label:
            return [float(c) for c in cells[1:]]
    raise AssertionError(f"docs/plasticity.md has no table row {label!r}")


def _docs_thornton(speed: str) -> list[float]:
    """The docs/plasticity.md "Against Thornton" row at `speed`: e FE, e Thornton, dent FE, dent Thornton."""
    for line in (REPO / "docs" / "plasticity.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 7 and cells[0] == speed:
            return [float(c) for c in cells[1:5]]
    raise AssertionError(f"docs/plasticity.md has no Thornton row at {speed} m/s")


def _check(text: str, out) -> None:
    # the run against Hertz, at the offset the mesh limit has
    _, _, offset = _number(r"contact time: NUM us \(Hertz NUM us, NUM %\)", text)
    assert offset == pytest.approx(CONTACT_TIME_OFFSET, abs=CONTACT_TIME_SPREAD)
    restitution, = _number(r"(?m)^restitution: NUM$", text)
    assert 0.999 < restitution <= 1.0  # elastic, no viscosity: 3e-4 of the energy left in the ball's waves
    drift, = _number(r"energy: final / initial - 1 = NUM", text)
    assert abs(drift) < 5e-3  # tests/run/test_simulation.py's bound of the energy after separation
    # the figure: a PNG with the Hertz curve (black) and the finite element one (matplotlib's first colour)
    figure = out / "force_vs_hertz.png"
    assert f"figure: {figure}" in text
    import matplotlib.image

    pixels = matplotlib.image.imread(figure)[..., :3]
    assert pixels.shape == (480, 720, 3)  # 6 x 4 in at 120 dpi
    blue = np.all(np.abs(pixels - np.array([0x1F, 0x77, 0xB4]) / 255) < 0.05, axis=-1).sum()
    black = np.all(pixels < 0.1, axis=-1).sum()
    assert blue > 500 and black > 500, (blue, black)
    # the sweep: three speeds, and Hertz's v^(-1/5) (tests/test_api.py argues the 0.01)
    speeds = [float(v) for v in re.findall(r"speed ([0-9.]+) m/s: contact time", text)]
    assert speeds == [1.0, 2.0, 3.0]
    exponent, = _number(r"contact time exponent: NUM \(Hertz -0.2\)", text)
    assert exponent == pytest.approx(-0.2, abs=0.01)
    assert (out / "sweep" / "sweep.csv").exists()
    # the j2 ball at 160 um: the row of docs/plasticity.md's mesh table, to its printed digits (the run is the
    # same; solver tolerances of 1e-9 move nothing at that precision): half a unit in the last place of the
    # table, twice
    e_doc, dent_doc, work_doc, _ = _docs_row("P1, 160 um")
    e, e_thornton = _number(r"j2 restitution: NUM \(Thornton 1997: NUM\)", text)
    dent, dent_thornton = _number(r"j2 dent: NUM um \(Thornton 1997: NUM um\)", text)
    work, _ = _number(r"j2 plastic work: NUM J of NUM J", text)
    assert e == pytest.approx(e_doc, abs=1e-5)
    assert dent == pytest.approx(dent_doc, abs=1e-3)
    assert work == pytest.approx(work_doc, abs=1e-5)
    # Thornton's model at 2 m/s, as docs/plasticity.md tabulates it (4 digits, 2 for the dent)
    _, e_thornton_doc, _, dent_thornton_doc = _docs_thornton("2")
    assert e_thornton == pytest.approx(e_thornton_doc, abs=1e-4)
    assert dent_thornton == pytest.approx(dent_thornton_doc, abs=1e-2)


@pytest.mark.subprocess
def test_the_tutorial_runs_and_its_numbers_hold(tmp_path):
    out = tmp_path / "tutorial"
    t0 = time.perf_counter()
    done = run_python([TUTORIAL, str(out)], timeout=180)
    wall = time.perf_counter() - t0
    assert done.returncode == 0, done.stdout + done.stderr
    _check(done.stdout, out)
    print(f"tutorial: {wall:.1f} s")


@pytest.mark.mpi
def test_the_tutorial_runs_on_two_ranks(tmp_path):
    """Under mpirun -n 2 every rank runs the cells: the same numbers, each line printed once (rank 0)."""
    out = tmp_path / "tutorial"
    done = run_python([TUTORIAL, str(out)], ranks=2, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    _check(done.stdout, out)
    assert done.stdout.count("j2 restitution:") == 1
