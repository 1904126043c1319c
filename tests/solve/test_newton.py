"""The nonlinear step (solve/newton.py) at unit level, on the coarse drop (160 um, 768 dofs) at 8 h/c_L.

Checked against references built here, not against the module's own numbers: the precomputed linear step
(solve/linear.py with the exact active-set LCP) from the same state at every step of a drop; the step's
residual assembled here from M and K (the KKT conditions of the bound-constrained step); central finite
differences of the residual (the consistent tangent of a yielding j2 ball) and of the potential (the line
search's merit function); a cold start of the predictor. The whole-run comparisons (summaries of j2 against
elastic, Newton against the precomputed step with a floor, max_it = 1 failing) are in tests/run/.

8 h/c_L (about 220 steps a drop) keeps each drop under a second: the step's equations are the same at any dt.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest
from conftest import REPO
from mpi4py import MPI
from petsc4py import PETSc

from impact_fenicsx.config.scene import load_scene
from impact_fenicsx.errors import SolverError
from impact_fenicsx.physics import forms
from impact_fenicsx.run.simulation import ImpactSimulation
from impact_fenicsx.solve.newton import NewtonStep

COARSE = REPO / "scenes" / "coarse.toml"
COMM = MPI.COMM_WORLD
FAST = ["time.cfl=8"]
J2 = ["ball.model=j2"]  # Y = 2 GPa, perfectly plastic: yields from step 13 of the 2 m/s drop at 8 h/c_L
ELASTIC_CASES = {
    "thesis": ["contact.scheme=thesis"],
    "redistributed": ["contact.scheme=redistributed"],
    "floor": ["contact.scheme=redistributed", "floor.model=elastic"],  # two bodies: Newton in the gap unknowns
}


@contextmanager
def simulation(*overrides):
    sim = ImpactSimulation(load_scene(COARSE, [*FAST, *overrides]), COMM)
    try:
        sim.start()
        yield sim
    finally:
        sim.destroy()


def _gmax(a) -> float:
    """max |a| over all ranks (0 for an empty local part)."""
    return COMM.allreduce(float(np.abs(a).max()) if np.size(a) else 0.0, op=MPI.MAX)


def _owned_bc_dofs(body) -> np.ndarray:
    n = body.scheme.u.getLocalSize()
    idx = np.concatenate([bc.dof_indices()[0] for bc in body.bcs])
    return idx[idx < n]


class Snapshot:
    """The state between two steps: every body's scheme vectors, a plastic field's committed state and the
    Newton step's f_int^k, to take two different steps from the same state."""

    def __init__(self, bodies, newton: NewtonStep | None = None):
        self.vecs = [(v, v.copy()) for b in bodies for v in b.scheme.state_vectors().values()]
        if newton is not None:
            self.vecs += [(p.f_int_old, p.f_int_old.copy()) for p in newton.parts]
        self.fields = [(b.plastic, {k: a.copy() for k, a in b.plastic.arrays().items()})
                       for b in bodies if b.plastic is not None]

    def saved(self, vec):
        return next(s for live, s in self.vecs if live is vec)

    def restore(self) -> None:
        for live, saved in self.vecs:
            saved.copy(live)
        for field, arrays in self.fields:
            field.restore(arrays)

    def destroy(self) -> None:
        for _, saved in self.vecs:
            saved.destroy()


def _step_residual_norm(sim, masses, snap, lam) -> float:
    """|R(x) - c F^T lambda| (2-norm over both bodies, Dirichlet rows left out) of the impulse schemes' step
    R(x) = M (x - u^k - h v^k) + h^2/4 K (x + u^k) (no viscosity, no gravity in the coarse scene), assembled
    here from each body's K and mass, with x = u^{k+1} and the step's contact forces."""
    total = 0.0
    for i, body in enumerate(sim.bodies):
        s = body.scheme
        h, u, v = s.h, snap.saved(s.u), snap.saved(s.v)
        t = s.u.duplicate()
        t.waxpy(-h, v, s.u)
        t.axpy(-1.0, u)  # x - u - h v
        r = s.u.duplicate()
        masses[i](t, r)
        t.waxpy(1.0, s.u, u)  # x + u
        ku = s.u.duplicate()
        body.K.mult(t, ku)
        r.axpy(h * h / 4.0, ku)
        ft = np.zeros(r.getLocalSize())
        side = sim.pair.sides[i]
        if i == 0:
            sim.cand.scatter(lam, ft)  # an upward unit force per candidate on the ball
        else:
            side.add_forces(lam, ft)  # the floor's share, downward
        ra = r.array
        ra -= s.c * ft
        ra[_owned_bc_dofs(body)] = 0.0
        total += float(np.dot(ra, ra))
        for vec in (t, r, ku):
            vec.destroy()
    return float(np.sqrt(COMM.allreduce(total)))


def _mass_operators(sim):
    """y = M x per body, with the scheme's mass: the consistent M assembled here for the thesis scheme, the
    lumped (redistributed) vector otherwise. Returns (operators, matrices to free)."""
    ops, mats = [], []
    for body in sim.bodies:
        s = body.scheme
        if getattr(s, "m", None) is None:
            M = forms.assemble_matrix(forms.mass_form(body.V, body.material.density), body.bcs)
            mats.append(M)
            ops.append(M.mult)
        else:
            ops.append(lambda x, y, m=s.m: y.pointwiseMult(m, x))
    return ops, mats


@pytest.fixture(scope="module", params=list(ELASTIC_CASES), ids=list(ELASTIC_CASES))
def lockstep(request):
    """An elastic drop through both step solvers: at every step the precomputed linear step (exact LCP) and
    the Newton step start from the same state (the Newton's result is kept). Per-step records of their
    differences, of Newton's iterations and active-set changes, and of the KKT quantities."""
    rows = []
    with simulation(*ELASTIC_CASES[request.param], "solver.step=linear", "contact.solver=active_set") as sim:
        newton = NewtonStep(sim.bodies, sim.pair, sim.scene, COMM, sim.scope, sim.timers)
        force = sim.plan.hertz["max_contact_force"]
        newton.set_force_scale(force)
        newton.trace = []
        masses, mats = _mass_operators(sim)
        try:
            lam, g = np.zeros(sim.pair.n), sim.pair.phi0.copy()
            nsteps = int(1.1 * sim.plan.hertz["contact_time"] / sim.plan.dt)  # to beyond the separation
            for k in range(1, nsteps + 1):
                t = k * sim.plan.dt
                snap = Snapshot(sim.bodies, newton)
                lin = sim.solver.advance(k, t, lam, g)
                lin_lam, lin_g = lin.lam.copy(), lin.gaps.copy()
                lin_u = [b.scheme.u.array.copy() for b in sim.bodies]
                snap.restore()
                cuts = newton.line_search_cuts
                res = newton.advance(k, t, lam, g)
                du = max(_gmax(b.scheme.u.array - ul) for b, ul in zip(sim.bodies, lin_u, strict=True))
                step = max(_gmax(b.scheme.u.array - snap.saved(b.scheme.u).array) for b in sim.bodies)
                trace = [e for e in newton.trace if e[0] == k]
                rows.append({
                    "du": du, "step": step, "dlam": float(np.abs(res.lam - lin_lam).max()),
                    "dg": float(np.abs(res.gaps - lin_g).max()), "its": res.newton_iterations,
                    # e[3]: the number of ranks whose part of the active set changed at that iteration
                    "changes": sum(e[3] > 0 for e in trace[1:]), "cuts": newton.line_search_cuts - cuts,
                    "residual": _step_residual_norm(sim, masses, snap, res.lam), "lam": res.lam.copy(),
                    "gaps": res.gaps.copy(), "force": force,
                })
                snap.destroy()
                lam, g = res.lam.copy(), res.gaps.copy()
            # |T^-T|_2 of the floor's change of unknowns x = T z + c: T = I + E with E (candidate rows, floor
            # columns) nilpotent, so T^-1 = I - E and |T^-T|_2 <= 1 + sqrt(|E|_1 |E|_inf)
            t_inv = 1.0
            if newton.two:
                e1, einf = (newton.T.norm(kind) - 1.0 for kind in (PETSc.NormType.NORM_1, PETSc.NormType.INFINITY))
                t_inv = 1.0 + float(np.sqrt(e1 * einf))
            scale = {"force": force, "c": newton.c, "tol": newton.tol, "length": sim.scene.mesh.size_contact,
                     "t_inv": t_inv}
        finally:
            newton.destroy()
            for M in mats:
                M.destroy()
    assert sum(np.count_nonzero(r["lam"]) > 0 for r in rows) > 100  # the drop made contact, over many steps
    return rows, scale


@pytest.mark.parallel
def test_elastic_newton_is_the_precomputed_step_at_every_step(lockstep):
    """The same linear complementarity problem by two methods, the linear step's LCP exact to round-off.
    Once its active set is found the elastic step is linear and Newton's direction solves it exactly (next
    test), so the two agree to LU round-off, cond(S) eps = 6e3 x 2.2e-16 ~ 1e-12 per solve: forces to 1e-11
    F_Hertz; displacements to 1e-8 of the step's increment, which is 1/900 of |u| (the rigid motion), so
    1.2e-9 in the worst case. Measured 3e-15 F_Hertz and 8e-12. newton.tol itself bounds neither usefully:
    a deliberately inexact Newton
    (directions scaled by 0.9) that stops at the tolerance differs by up to 1.1 newton.tol F_Hertz and 2400
    newton.tol of the increment (J^-1 amplifies the residual off the contact)."""
    rows, _ = lockstep
    force = rows[0]["force"]
    assert max(r["dlam"] for r in rows) <= 1e-11 * force
    for r in rows:
        assert r["du"] <= 1e-8 * r["step"]
        assert r["dg"] <= 1e-8 * r["step"]  # the gaps are displacements of the candidates


@pytest.mark.parallel
def test_an_elastic_step_takes_one_iteration_per_active_set_change_plus_one(lockstep):
    """The module's claim: with a fixed active set the elastic step is linear and the (exact) Newton direction
    solves it, so every iteration but the last changes the active set, and no line search cut is needed
    (the potential is quadratic: the full step halves it). The previous step's contact set as the first guess
    keeps it to one or two iterations at 8 h/c_L (measured: one change at most per step)."""
    rows, _ = lockstep
    for r in rows:
        assert r["its"] == r["changes"] + 1
        assert r["cuts"] == 0
    assert max(r["its"] for r in rows) <= 2
    assert sum(r["its"] for r in rows) < 1.05 * len(rows)  # measured: 1 to 3 steps of 2 in about 230


@pytest.mark.parallel
def test_the_converged_elastic_step_satisfies_the_kkt_conditions(lockstep):
    """At every step: lambda >= 0; the gaps >= 0 to the module's bound tolerance 1e-12 size_contact;
    lambda_i g_i = 0 (the active candidates sit on their bound); and the step's residual, assembled here from
    M and K, equals c F^T lambda to newton.tol c F_Hertz (the stopping test off the active set, and
    lambda_i = R_i / c on it; with a floor the test is on T^T R, so the bodies' own residual is within
    |T^-T| of it). Measured: 1e-25 against 1.2e-19 (the elastic step is exact)."""
    rows, sc = lockstep
    bound = 1e-12 * sc["length"]
    for r in rows:
        lam, g = r["lam"], r["gaps"]
        assert lam.min() >= 0.0
        assert g.min() >= -bound
        assert np.abs(lam * g).max() <= bound * lam.max()
        assert r["residual"] <= sc["t_inv"] * sc["tol"] * sc["c"] * sc["force"]


def _advance(sim, steps: int) -> None:
    """Advance the run's own step solver `steps` steps from where its loop state is."""
    st = sim.state
    for _ in range(steps):
        st.k += 1
        res = sim.solver.advance(st.k, st.k * sim.plan.dt, st.lam, st.g)
        st.lam[:], st.g[:] = res.lam, res.gaps


def _yielding_state(sim, steps: int = 30) -> None:
    """The j2 drop advanced to a loading step with a growing plastic zone (step 30 of 271)."""
    _advance(sim, steps)
    assert _gmax(sim.ball.plastic.alpha) > 0.0


def _random_direction(part, seed: int):
    """A direction of unit max norm, zero at the Dirichlet dofs, the same on any partition in distribution."""
    d = part.x.duplicate()
    d.array[:] = np.random.default_rng(seed + COMM.rank).normal(size=d.getLocalSize())
    d.array[_owned_bc_dofs(part.body)] = 0.0
    d.scale(1.0 / _gmax(d.array))
    return d


@pytest.mark.parallel
@pytest.mark.parametrize("scheme", ["thesis", "redistributed"])
def test_the_jacobian_of_a_yielding_ball_is_the_derivative_of_its_residual(scheme):
    """J d = (R(x + e d) - R(x - e d)) / 2e at the predictor of a loading step (about 80 of the 4134
    quadrature points yield), for the consistent mass (in the tangent form) and the lumped one (added on the
    diagonal). Central differences at e = 1e-5 |x|: truncation O(e^2) (2e-9 at 1e-4 |x|, 2e-11 at 1e-5 on a
    step with 200 yielding points), round-off eps |R| / (e |J d|) ~ 1e-11; measured 8e-12 and 9e-12 here.
    1e-8 lies above those and far below the error of the elastic Jacobian at the same point (measured 2e-3
    of |J d|, asserted > 1e-4: the check sees the plastic part of the tangent)."""
    with simulation(*J2, f"contact.scheme={scheme}") as sim:
        _yielding_state(sim, 30)
        part = sim.solver.parts[0]
        x0 = part.predictor().copy()
        part.evaluate()
        yielding = COMM.allreduce(int(part.field.trial.plastic.sum()))
        assert yielding > 50
        J = part.jacobian()
        d = _random_direction(part, 1)
        e = 1e-5 * _gmax(x0.array)
        plus, minus, jd, sd = (x0.duplicate() for _ in range(4))
        part.x.waxpy(e, d, x0)
        part.evaluate()
        part.residual(plus)
        part.x.waxpy(-e, d, x0)
        part.evaluate()
        part.residual(minus)
        J.mult(d, jd)
        part.S_aij.mult(d, sd)
        fd = (plus.array - minus.array) / (2.0 * e)
        scale = _gmax(jd.array)
        assert _gmax(fd - jd.array) <= 1e-8 * scale
        assert _gmax(fd - sd.array) > 1e-4 * scale
        for vec in (x0, plus, minus, jd, sd, d):
            vec.destroy()


def _jacobian_against_full_assembly(part) -> tuple[float, float, int]:
    """(|J - J_full|_F, |J_full - J_elastic|_F) / |J_full|_F at the part's last evaluation, J = part.jacobian()
    and J_full = the consistent tangent assembled over the mesh; the scale leaves out the unit Dirichlet rows
    (those alone are |J|_F ~ 7 in these units). Also the yielding cells' dofs that are ghosts here."""
    J = part.jacobian()
    ref = part._assemble_full(elastic=False)
    plastic, diff, scaled = ref.copy(), ref.copy(), ref.copy()
    plastic.axpy(-1.0, part.J_base, PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
    diff.axpy(-1.0, J, PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
    lo, _ = part.x.getOwnershipRange()
    scaled.zeroRowsColumns((_owned_bc_dofs(part.body) + lo).astype(PETSc.IntType), diag=0.0)
    norm = scaled.norm(PETSc.NormType.FROBENIUS)
    d, p = diff.norm(PETSc.NormType.FROBENIUS) / norm, plastic.norm(PETSc.NormType.FROBENIUS) / norm
    for mat in (ref, plastic, diff, scaled):
        mat.destroy()
    dofs, _ = part.field.tangent_correction(1.0)
    return d, p, int(np.count_nonzero(dofs >= part.x.getLocalSize()))


@pytest.mark.parallel
@pytest.mark.parametrize("case", [
    [*J2, "contact.scheme=thesis"],
    [*J2, "contact.scheme=redistributed"],
    ["contact.scheme=redistributed", "floor.model=j2", "floor.youngs_modulus=70e9", "floor.poisson_ratio=0.33",
     "floor.density=2700", "floor.yield_strength=300e6"],
    [*J2, "contact.scheme=redistributed", 'geometry.kinematics="3d"'],
], ids=["thesis", "redistributed", "j2-floor", "3d-quarter"])
def test_the_jacobian_on_the_yielding_cells_is_the_full_consistent_tangent(case):
    """BodyNewton.jacobian (the elastic Jacobian plus c (K_t - K) of the yielding cells, added over their local
    dofs with the Dirichlet rows and columns left out) equals the consistent tangent assembled over the whole
    mesh (_assemble_full) to round-off: the consistent mass in the form (thesis), the lumped one on the
    diagonal (redistributed), a yielding aluminium floor with its fixed base (two bodies). Two states: the
    predictor of a loading step (14-28 yielding cells under the contact), and a random field of 1e-4 m that
    yields nearly everywhere, so that on 2 ranks yielding cells touch the ghost dofs of the partition
    boundary (the contact zone is on one rank). Frobenius norms relative to |J| without the Dirichlet rows:
    the difference to 1e-12 of it and 1e-10 of the plastic part |J_full - J_elastic|, which is > 1e-4 (the
    check sees the correction). The 3D quarter ball (Mandel 6-vectors, one point a tetrahedron, the symmetry
    planes' Dirichlet rows) likewise. Measured on 1 and 2 ranks: differences 4e-19 to 1e-18 at the predictor
    (plastic parts 4e-4 to 1.3e-3), 1.5e-16 to 2.6e-16 at the random field (plastic parts 0.12 to 0.48, 4110 to
    4196 points yielding, 140 to 224 ghost dofs in yielding cells on 2 ranks)."""
    with simulation(*case) as sim:
        _advance(sim, 30)
        checked = 0
        for part in sim.solver.parts:
            if part.field is None:
                continue
            part.predictor()
            part.evaluate()
            assert COMM.allreduce(int(part.field.trial.plastic.sum())) > 20
            d, p, _ = _jacobian_against_full_assembly(part)
            assert d <= 1e-12 and d <= 1e-10 * p and p > 1e-4
            d = _random_direction(part, 7)
            part.x.axpy(1e-4, d)
            d.destroy()
            part.evaluate()
            yielding = COMM.allreduce(int(part.field.trial.plastic.sum()))
            assert yielding > COMM.allreduce(part.field.points.n) // 2
            d, p, ghosts = _jacobian_against_full_assembly(part)
            ghosts = COMM.allreduce(ghosts)
            assert d <= 1e-12 and d <= 1e-10 * p and p > 1e-4
            assert ghosts > 0 or COMM.size == 1
            checked += 1
        assert checked == len([b for b in sim.bodies if b.plastic is not None]) > 0


@pytest.mark.parallel
@pytest.mark.parametrize("model", [[], J2], ids=["elastic", "j2"])
def test_the_line_search_potential_has_the_residual_as_gradient(model):
    """(Pi(x + e d) - Pi(x - e d)) / 2e = R(x) . d for BodyNewton's potential (merit_terms), which the line
    search's Armijo test relies on, with every term present: inertia (the thesis scheme's consistent mass),
    Kelvin-Voigt viscosity, the internal force (for j2 the incremental potential of a yielding state),
    f_int^k and gravity. The point is the predictor plus a momentum-free random field of 1e-8 m (2 % of the
    step's motion), so that no term's gradient vanishes (measured shares of R . d: inertia 14 %, viscosity
    28 %, internal force 44 %, f_int^k 14 %). Along a random d: central differences are exact for the
    quadratic elastic potential and O(e^2) for j2 at e = 1e-4 |x|; measured 1e-9 (elastic, the round-off of
    the potential's cancelling terms) and 2e-8 (j2); 1e-6 is above both and below any term's error of 1e-5
    of itself. Along the rigid translation e_z only gravity works (K e_z = D e_z = 0, no strain, no momentum
    in the offset), so R . e_z is the closed form h^2/2 g m (the weight's share of the step), to 1e-7: the
    round-off of K x, whose terms carry the rigid translation (1e5 N each, 1e-16 of it per row), measured
    1.1e-9. pytest.approx gets abs=0: its default abs=1e-12 would swallow these 1e-11 and 1e-15 numbers."""
    with simulation(*model, "contact.scheme=thesis", "viscosity.lambda_v=12.1e3", "viscosity.mu_v=8.08e3",
                    "gravity=9.81", "solver.step=newton") as sim:
        _advance(sim, 30)  # mid-loading: the next step's predictor yields for j2
        part, s, body = sim.solver.parts[0], sim.scheme, sim.ball
        x0 = part.predictor().copy()
        w = _random_direction(part, 3)
        w.axpy(-body.mz.dot(w) / body.mass, body.ez)  # no vertical momentum: M (x - u - h v) . e_z = 0
        w.array[_owned_bc_dofs(body)] = 0.0  # (e_z has no radial part: the axis rows stay zero)
        x0.axpy(1e-8, w)
        x0.copy(part.x)
        part.evaluate()
        if model:
            assert COMM.allreduce(int(part.field.trial.plastic.sum())) > 50
        R = x0.duplicate()
        part.residual(R)

        def potential(d, step):
            part.x.waxpy(step, d, x0)
            part.evaluate()
            terms = COMM.allreduce(part.merit_terms())
            return float(np.sum(terms)), float(np.abs(terms).sum())

        d = _random_direction(part, 2)
        for direction, e in ((d, 1e-4 * _gmax(x0.array)), (body.ez, 1e-6)):
            slope = R.dot(direction)
            (p_plus, scale), (p_minus, _) = potential(direction, e), potential(direction, -e)
            assert abs(slope) * e > 1e4 * np.finfo(float).eps * scale  # the difference is above round-off
            assert (p_plus - p_minus) / (2.0 * e) == pytest.approx(slope, rel=1e-6, abs=0.0)
        assert R.dot(body.ez) == pytest.approx(0.5 * s.h**2 * 9.81 * body.mass, rel=1e-7, abs=0.0)
        for vec in (x0, R, d, w):
            vec.destroy()


@pytest.mark.parallel
def test_fresh_tangents_converge_superlinearly_in_a_yielding_step():
    """Newton with the consistent tangent refreshed at every iteration (CHORD_CONTRACTION = 0: the chord
    tangent never kept) on a loading step of the j2 drop: the residual ratios shrink from one iteration to the
    next and stay far below the chord's contraction on the same step (4e-3 after its fresh first tangent,
    then 0.15-0.23: 10 iterations against 3). Residuals below 1e-7 c F_Hertz are left out: there the
    iteration is within a few hundred newton.tol of the solution and round-off blurs the ratios.
    Measured: 3.6e-2, 1.5e-4, 1.8e-7 c F_Hertz."""
    with simulation(*J2) as sim:
        _yielding_state(sim, 30)
        nw = sim.solver
        nw.CHORD_CONTRACTION = 0.0
        nw.trace = []
        st = sim.state
        nw.advance(31, 31 * sim.plan.dt, st.lam, st.g)
        r = [e[2] for e in nw.trace if e[2] > 1e-7]
        ratios = [b / a for a, b in zip(r, r[1:], strict=False)]
        assert len(ratios) >= 2
        assert all(q2 < q1 for q1, q2 in zip(ratios, ratios[1:], strict=False))
        assert max(ratios) < 1e-2  # the chord: 0.15-0.23 after its first iteration


@pytest.mark.parallel
@pytest.mark.parametrize("model", [[], J2], ids=["elastic", "j2"])
def test_the_last_contact_set_as_predictor_gives_the_cold_start_answer(model):
    """From the same mid-impact state (step 61, at least 4 candidates in contact), the step started with the
    last step's contact set on its bounds (lam of the last step) and the cold start (lam = 0: only the
    penetrating candidates pushed back to their bounds) reach the same u^{k+1} and forces: the step's solution
    is unique (a convex potential); the warm start needs fewer iterations for j2 (measured 7 against 11) and
    no more for the elastic ball (1 and 1). Elastic: both are exact, so to round-off as in the comparison
    with the linear step (forces 1e-11 F_Hertz, displacements 1e-8 of the increment; measured 0 and 1e-15).
    j2: forces to 20 newton.tol (the residual off the active set is below newton.tol, the test below; measured
    before that fix up to 3.5), displacements to 1e-6 of the increment (measured 1.2e-7:
    the perfectly plastic tangent is soft along the flow, so J^-1 takes the residual of the free dofs about
    100 times further than the contact forces' relative error)."""
    with simulation(*model, "solver.step=newton") as sim:
        nw, st = sim.solver, sim.state
        _advance(sim, 60)
        assert np.count_nonzero(st.lam) >= 4
        k, t = st.k + 1, (st.k + 1) * sim.plan.dt
        snap = Snapshot(sim.bodies, nw)
        u0 = snap.saved(sim.scheme.u).array
        warm = nw.advance(k, t, st.lam, st.g)
        warm_lam, warm_u, warm_its = warm.lam.copy(), sim.scheme.u.array.copy(), warm.newton_iterations
        snap.restore()
        cold = nw.advance(k, t, np.zeros_like(st.lam), st.g)
        tol_force, tol_u = (20.0 * nw.tol, 1e-6) if model else (1e-11, 1e-8)
        assert np.abs(cold.lam - warm_lam).max() <= tol_force * nw.force_scale
        assert _gmax(sim.scheme.u.array - warm_u) <= tol_u * _gmax(warm_u - u0)
        # the predictor's purpose: j2 needs fewer iterations from the last contact set (elastic: one either way)
        assert warm_its < cold.newton_iterations if model else warm_its <= cold.newton_iterations
        snap.destroy()


def test_a_yielding_step_stops_below_newton_tol_off_the_active_set():
    """The module's stopping rule, read back from the last residual of each step (NewtonStep.R at the final
    iterate, its active rows, lam > 0, left out): below newton.tol c F_Hertz at every step of the loading phase.
    When newton.py measured it as sqrt(|R|^2 - |R_A|^2), the cancellation left sqrt(eps) |R_A| ~ 5e-9 c F_Hertz
    of round-off and a step stopped at up to 3.47 newton.tol (step 54); it now sums the free rows."""
    with simulation(*J2) as sim:
        nw, st = sim.solver, sim.state
        atol = nw.tol * nw.c * nw.force_scale
        worst = 0.0
        for _ in range(60):
            st.k += 1
            res = nw.advance(st.k, st.k * sim.plan.dt, st.lam, st.g)
            st.lam[:], st.g[:] = res.lam, res.gaps
            r = nw.R.array_r.copy()
            r[sim.cand.local_dofs[res.lam[sim.cand.slots] > 0.0]] = 0.0
            worst = max(worst, float(np.sqrt(COMM.allreduce(float(r @ r)))) / atol)
        assert worst <= 1.0


@pytest.mark.parallel
def test_a_scheme_without_the_impulse_form_is_refused():
    """Newmark's displacement form has no residual in u^{k+1} for the Newton step: a named error, not a
    wrong step."""
    with simulation("contact.scheme=redistributed_newmark") as sim:
        with pytest.raises(SolverError, match="redistributed_newmark.*has no nonlinear step"):
            NewtonStep(sim.bodies, sim.pair, sim.scene, COMM, sim.scope, sim.timers)
