"""The ball in 3D (issue 17): the quarter, half and full models against each other, against the axisymmetric run
and Hertz; free flight of a translating, spinning ball; the ledger; what the 3D model refuses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpi4py import MPI

from impact_fenicsx.config.scene import SceneError, load_scene
from impact_fenicsx.geometry.mesh3d import MeshError
from impact_fenicsx.run.simulation import ImpactSimulation

COARSE = ["mesh.size_contact=160e-6", "mesh.size_far=1e-3", 'contact.scheme="redistributed"']
KEYS = ("contact_time", "max_contact_force", "restitution", "max_indentation", "max_contact_radius")


def _run(overrides):
    scene = load_scene("scenes/coarse.toml", overrides)
    sim = ImpactSimulation(scene, MPI.COMM_WORLD)
    try:
        for _ in sim.steps():
            pass
        return sim.summary(), np.array(sim.history), sim.history_columns
    finally:
        sim.destroy()


@pytest.fixture(scope="module")
def quarter():
    return _run(['geometry.kinematics="3d"'])


@pytest.fixture(scope="module")
def axisymmetric():
    return _run([])


@pytest.mark.parallel
def test_half_model_equals_the_quarter(quarter):
    """The half ball is the quarter mirrored (geometry/mesh3d.py): a normal impact on it gives the quarter's
    numbers to the solver's tolerance (measured 6e-13 relative; the full ball, 7e-13, in docs/3d.md)."""
    half, _, _ = _run(['geometry.kinematics="3d"', 'geometry.symmetry="half"'])
    q = quarter[0]
    assert half["symmetry"] == "half" and q["symmetry"] == "quarter"
    assert half["dofs"] > 1.7 * q["dofs"]
    for k in KEYS:
        assert half[k] == pytest.approx(q[k], rel=1e-8), k


@pytest.mark.parallel
def test_quarter_against_axisymmetric_and_hertz(quarter, axisymmetric):
    """Both discretisations of the same ball at 160 um against each other and Hertz (analysis/hertz.py).

    Measured here: contact time 3D -2.84 %, axisymmetric -1.87 % from Hertz; at 40 um -2.10 % and -1.80 %, and
    on finer meshes both go to about -1.8 % (the finite ball's own offset from the quasi-static Hertz time, see
    docs/validation.md). The tetrahedra are stiffer on this coarse mesh: the two differ by 1.0 % here and by
    0.30 % at 40 um (docs/3d.md). Tolerances: the measured 160 um differences with a 30 % margin."""
    q, a = quarter[0], axisymmetric[0]
    hertz = q["hertz"]
    assert q["kinematics"] == "3d" and a["kinematics"] == "axisymmetric"
    assert q["contact_time"] / hertz["contact_time"] - 1 == pytest.approx(-0.0284, abs=0.01)
    assert q["contact_time"] / a["contact_time"] - 1 == pytest.approx(-0.0099, abs=0.004)
    assert q["max_contact_force"] / a["max_contact_force"] - 1 == pytest.approx(0.0178, abs=0.006)
    # the contact radius from the active nodes' area (3D) and from the outermost node (axisymmetric): Hertz's
    # a within a cell (160 um) of both
    assert abs(q["max_contact_radius"] - hertz["max_contact_radius"]) < 160e-6
    # an elastic ball comes back at e = 1 but for what stays in vibration (1.3e-4 in 3D, 1.6e-4 axisymmetric)
    assert 0.9995 < q["restitution"] <= 1.0
    assert q["restitution"] == pytest.approx(a["restitution"], abs=1e-4)


@pytest.mark.parallel
def test_ledger_closes_in_3d(quarter):
    """Every history row's ledger residual (J) is within the CG tolerance of the initial energy (the step's energy
    identity holds for the exact solve: each CG solve to rtol 1e-8 of its right-hand side leaves a residual force
    of that order; measured 7.4e-10 E0 at most, where the direct 2D solve leaves 1e-15), and energy never rose."""
    s, hist, cols = quarter
    res = hist[:, cols.index("ledger_residual")]
    assert np.abs(res).max() <= 1e-8 * s["energy_initial"]
    assert s["energy_max_rel_increase"] <= 1e-10
    # the history's force is the whole ball's: its peak is the summary's
    assert hist[:, cols.index("contact_force")].max() == pytest.approx(s["max_contact_force"], rel=1e-12)


@pytest.mark.parallel
def test_free_flight_of_a_spinning_ball():
    """A ball thrown up and sideways with a spin (no contact) keeps its momentum and angular momentum to
    round-off, and the small-strain rotation u = t w x X strains nothing: an infinitesimal rotation is in the
    kernel of K, so the elastic energy stays at round-off of the kinetic (the theta^2 / 2 of a finite rotation
    is a change of shape the linear model does not see; docs/3d.md says when it matters)."""
    scene = load_scene("scenes/coarse.toml", ['geometry.kinematics="3d"', 'geometry.symmetry="none"',
                                              "mesh.size_contact=1e-3", "mesh.size_far=2.5e-3",
                                              "time.max_steps=40", "output.xdmf=false"])
    sim = ImpactSimulation(scene, MPI.COMM_WORLD)
    try:
        sim.start()
        ball = sim.ball
        n = ball.V.dofmap.index_map.size_local
        X = ball.owned_node_coordinates()
        V0 = np.array([0.7, -0.2, 1.5])  # m/s, away from the floor
        w0 = np.array([300.0, -1200.0, 800.0])  # rad/s
        ball.scheme.v.array[:] = (V0 + np.cross(w0, X)).ravel()[: 3 * n]  # owned entries (not ghosted)
        sim.energy_initial = sim.ledger.start(1e-30)  # the ledger counts from this state
        start = ball.rigid_body_motion(None)
        # the centre of mass of the graded, faceted mesh sits microns below the origin: v_cm = V0 + w0 x c
        assert np.linalg.norm(start["centre"]) < 1e-5
        assert start["velocity"] == pytest.approx(V0 + np.cross(w0, start["centre"]), rel=1e-12, abs=1e-12)
        assert start["angular_velocity"] == pytest.approx(w0, rel=1e-10)
        kinetic0 = ball.kinetic_energy()
        for rep in sim.steps():
            assert rep.contact_force == 0.0
        end = ball.rigid_body_motion(None)
        p = float(np.linalg.norm(start["momentum"]))
        L = float(np.linalg.norm(start["angular_momentum"]))
        assert np.abs(end["momentum"] - start["momentum"]).max() <= 1e-12 * p
        assert np.abs(end["angular_momentum"] - start["angular_momentum"]).max() <= 1e-10 * L
        assert ball.elastic_energy() <= 1e-12 * kinetic0
        assert ball.kinetic_energy() == pytest.approx(kinetic0, rel=1e-12)
        # the rotation the run saw, and the shape error a finite rotation would have made (R theta^2 / 2)
        theta = float(np.linalg.norm(w0)) * sim.state.t
        assert theta < 0.05
        summary = sim.summary()
        assert summary["angular_velocity_final"] == pytest.approx(w0, rel=1e-9)
        # R theta^2 / 2 = 0.8 um against no indentation: the run says so
        assert any("R theta^2 / 2" in w for w in summary["warnings"])
    finally:
        sim.destroy()


def test_the_3d_model_refuses_what_it_cannot_do():
    """Each refusal names the key, its value and the way out."""
    cases = {
        'floor.model="elastic"': "floor.model = 'elastic' in 3D",
        'ball.model="j2"\0solver.step="linear"': "solver.step = 'linear' needs a linear material",
        'contact.scheme="redistributed_newmark"': "contact.scheme = 'redistributed_newmark' in 3D",
        "mesh.degree=2": "mesh.degree = 2 in 3D",
        "stress.enabled=true": "stress.enabled = true in 3D",
    }
    for override, text in cases.items():
        with pytest.raises(SceneError) as info:
            load_scene("scenes/coarse.toml", ['geometry.kinematics="3d"', *override.split("\0")])
        assert text in str(info.value)
    with pytest.raises(SceneError) as info:
        load_scene("scenes/coarse.toml", ['geometry.symmetry="half"'])
    assert "geometry.symmetry = 'half'" in str(info.value) and "axisymmetric" in str(info.value)


def test_kinematics_is_chosen_and_said():
    """auto: axisymmetric for the normal impact of every scene today; 3d when asked, as the quarter model."""
    s = load_scene("scenes/coarse.toml")
    assert (s.kinematics, s.symmetry, s.symmetry_copies) == ("axisymmetric", None, 1)
    assert "normal impact" in s.kinematics_reason
    s = load_scene("scenes/coarse.toml", ['geometry.kinematics="3d"'])
    assert (s.kinematics, s.symmetry, s.symmetry_copies) == ("3d", "quarter", 4)


def test_a_mesh_too_fine_is_refused_before_meshing(tmp_path):
    """The estimate is in the message, and nothing was meshed (no mesh file appeared)."""
    import impact_fenicsx.geometry.mesh3d as m3

    scene = load_scene("scenes/coarse.toml", ['geometry.kinematics="3d"', "mesh.size_contact=2e-6"])
    before = set(m3.MESH_DIR.glob("ball3d-*"))
    with pytest.raises(MeshError) as info:
        ImpactSimulation(scene, MPI.COMM_WORLD)
    assert "tetrahedra estimated" in str(info.value) and "mesh.size_contact" in str(info.value)
    assert set(m3.MESH_DIR.glob("ball3d-*")) == before
    assert math.isfinite(m3.estimate_cells(m3.Mesh3DParameters(0.01, 2e-6, 1e-3, 1e-3, 1.6e-3, "quarter")))


J2 = ['ball.model="j2"', "ball.yield_strength=2e9"]  # scenes/plastic.toml's steel, at 160 um


@pytest.fixture(scope="module")
def plastic_quarter():
    return _run(['geometry.kinematics="3d"', *J2])


@pytest.mark.parallel
def test_a_j2_quarter_ball_against_the_axisymmetric_one(plastic_quarter):
    """The j2 ball in 3D (the 6-component return map in the Newton step, CG + GAMG directions) against the
    axisymmetric j2 ball of the same scene, and its own ledger.

    Measured (scenes/plastic.toml, 1 rank): at 160 um the quarter against the axisymmetric run, restitution
    0.8194 / 0.8369 (-2.1 %), permanent dent 9.83 / 9.59 um (+2.4 %), plastic work 19.30 / 17.67 mJ (+9.2 %),
    plastic zone 1.149 / 1.163 mm^3 (-1.2 %); at 80 um (docs/3d.md) the same within 0.3 %, 0.3 %, 1.0 % and
    1.0 %: the coarse tetrahedra's one point a cell. Tolerances: the 160 um differences with a 40 % margin.
    The ledger closes to the CG tolerance, as the elastic 3D run's, and the plastic work is the ledger's."""
    q, hist, cols = plastic_quarter
    a, _, _ = _run(J2)
    assert q["kinematics"] == "3d" and q["step_solver"] == "newton" and a["kinematics"] == "axisymmetric"
    assert q["restitution"] == pytest.approx(a["restitution"], rel=0.03)
    assert q["restitution"] < 0.9 < a["restitution"] + 0.1  # the plastic ball keeps a tenth of the energy
    assert q["permanent_dent"] == pytest.approx(a["permanent_dent"], rel=0.035)
    assert q["plastic_dissipation"] == pytest.approx(a["plastic_dissipation"], rel=0.13)
    assert q["plastic_zone_volume"] == pytest.approx(a["plastic_zone_volume"], rel=0.02)  # the whole ball's
    res = hist[:, cols.index("ledger_residual")]
    assert np.abs(res).max() <= 1e-8 * q["energy_initial"] and q["energy_max_rel_increase"] <= 1e-10
    assert hist[-1, cols.index("plastic_work")] == pytest.approx(q["energy_plastic"], rel=1e-12)
