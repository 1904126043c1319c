"""The stability suite (issue 6, impact_fenicsx/studies/stability.py, run by benchmarks/stability.py): its fast
cases, and the must-show checks.

Each case runs once per session (outcomes are cached) through cli.run_scene into an MPI-safe temporary
folder; the cases marked slow are the small-step rungs of the dt ladder and the variants of the table that
repeat a quick case with another scheme, solver or resolution.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest
from conftest import REPO
from mpi4py import MPI

from impact_fenicsx.studies.stability import (
    CASES,
    ENERGY_ROUND_OFF,
    HERTZ_TIME,
    PENETRATION_BOUND,
    SCENES,
    judge,
    run_case,
)
from impact_fenicsx.config.scene import load_scene
from impact_fenicsx.run.plan import plan_run

BY_NAME = {c.name: c for c in CASES}


@pytest.fixture(scope="module")
def root():
    """One temporary folder for the module, the same path on every rank."""
    comm = MPI.COMM_WORLD
    tmp = tempfile.TemporaryDirectory(prefix="stability-") if comm.rank == 0 else None
    path = Path(comm.bcast(tmp.name if tmp else None, root=0))
    yield path
    comm.Barrier()
    if tmp is not None:
        tmp.cleanup()


@pytest.fixture(scope="module")
def outcome(root):
    """outcome(name) runs the case of that name once and returns (Outcome, verdict, checks)."""
    cache = {}

    def get(name):
        if name not in cache:
            case = BY_NAME[name]
            o = run_case(case, root)
            cache[name] = (o, *judge(case, o))
        return cache[name]

    return get


def _param(case):
    return pytest.param(case.name, id=case.name, marks=() if case.quick else pytest.mark.slow)


@pytest.mark.parametrize("name", [_param(c) for c in CASES])
def test_suite_case(outcome, name):
    """Every case comes out as the table says: finite, energy within its scheme's bound, no penetration,
    its warnings in summary.json, its own checks; an expected failure stops with its named error."""
    o, verdict, checks = outcome(name)
    failed = [text for ok, text in checks if not ok]
    assert verdict in ("pass", "detected"), failed


def test_redistributed_bounded_at_20_cfl_and_matches_hertz(outcome):
    """Issue 6 must-show: the new scheme at 20 h/c_L on the coarse drop keeps the energy (no rise beyond
    the step solve's round-off) and gives Hertz's contact time within 5 %."""
    o, verdict, _ = outcome("ladder-redistributed-20")
    s = o.summary
    assert s["scheme"] == "redistributed" and s["dt_over_cfl"] == pytest.approx(20.0)
    assert s["energy_max_rel_increase"] <= ENERGY_ROUND_OFF
    assert s["energy_final"] <= s["energy_initial"]
    assert s["contact_time"] == pytest.approx(s["hertz"]["contact_time"], rel=HERTZ_TIME)
    assert s["max_penetration"] <= PENETRATION_BOUND * o.scene.mesh.size_contact


@pytest.mark.parametrize("scheme", ["thesis", "redistributed"])
def test_dissipative_schemes_have_no_step_limit(outcome, scheme):
    """Contact work -lambda^{k+1}.g^k <= 0 (lumped B = C^T W): no energy rise from 1 to 100 h/c_L, and the
    energy lost grows with dt (impact loss of the position-level contact), from 2e-6 to 0.7 %."""
    losses = []
    for cfl in (1, 4, 20, 100):
        s = outcome(f"ladder-{scheme}-{cfl}")[0].summary
        assert s["energy_max_rel_increase"] <= ENERGY_ROUND_OFF
        losses.append(1.0 - s["energy_final"] / s["energy_initial"])
    assert all(0.0 <= a < b for a, b in zip(losses, losses[1:], strict=False))
    assert losses[-1] < 0.01


def test_newmark_release_gain_is_stopped(outcome):
    """redistributed_newmark gains energy at release; at 100 h/c_L (+0.39 %) the run must stop, say so,
    name the scheme and the cure, and leave no summary.json."""
    o, verdict, _ = outcome("ladder-redistributed_newmark-100")
    assert verdict == "detected"
    assert o.error.startswith("InstabilityError: redistributed_newmark scheme: energy grew by")
    assert "smaller time.dt" in o.error and not (o.folder / "summary.json").exists()


def test_p1_locking_is_warned_and_p2_fixes_it(outcome):
    """Rubber at nu = 0.499: P1 locks (contact time 16 % short of Hertz, with the warning), P2 with the
    thesis scheme is within the 2 % of the compressible coarse drop, without the warning."""
    p1 = outcome("rubber_nu0499")[0].summary
    p2 = outcome("rubber_nu0499_p2")[0].summary
    t_hertz = p1["hertz"]["contact_time"]
    assert p1["contact_time"] < 0.9 * t_hertz
    assert any("lock" in w for w in p1["warnings"])
    assert p2["contact_time"] == pytest.approx(t_hertz, rel=HERTZ_TIME)
    assert not any("lock" in w for w in p2["warnings"])


def test_locking_warning_in_plan():
    """plan_run warns for nu > 0.45 on P1 before any work, and not for P2 (which the redistributed scheme now
    takes too: its mass is lumped by diagonal scaling, all nodal masses positive)."""
    scene = load_scene(SCENES / "rubber_nu049.toml")
    assert any("lock" in w for w in plan_run(scene).warnings)
    assert not any("lock" in w for w in plan_run(scene.with_overrides(["ball.poisson_ratio=0.4"])).warnings)
    assert not any("lock" in w for w in plan_run(scene.with_overrides(["mesh.degree=2"])).warnings)


def test_fast_impact_warns_with_measured_strain(outcome):
    o, _, _ = outcome("fast_200")
    on_disk = json.loads((o.folder / "summary.json").read_text())
    strain = [w for w in on_disk["warnings"] if w.startswith("peak strain about")]
    assert len(strain) == 1
    assert 0.15 < float(strain[0].split()[3]) < 0.3  # Hertz at 200 m/s: 2/pi sqrt(delta/R) ~ 0.21
    slow = outcome("ladder-redistributed-20")[0].summary  # 2 m/s: strain 0.035, no warning
    assert not any("peak strain" in w for w in slow["warnings"])


def test_too_few_tao_iterations_stop_with_petsc_reason(outcome):
    o, verdict, _ = outcome("lcp_max_it")
    assert verdict == "detected"
    assert "DIVERGED_MAXITS" in o.error and "TAO" in o.error
    assert (o.folder / "error.txt").exists() and not (o.folder / "summary.json").exists()


def test_resting_ball_reaches_static_hertz(outcome):
    """Resting under gravity: F = m g, indentation Hertz's delta, no drift or sinking (the case's checks)."""
    o, verdict, checks = outcome("gravity_rest")
    assert verdict == "pass", [text for ok, text in checks if not ok]
    assert o.summary["impact_speed"] == 0.0 and o.summary["hertz"] is None


def test_suite_scenes_are_all_used():
    used = {c.scene for c in CASES}
    bundled = {p.stem for p in (REPO / "scenes" / "stability").glob("*.toml")}
    assert bundled == used
