"""The precomputed linear step (solve/linear.py) at unit level, on the coarse drop (160 um) at 8 h/c_L.

u^{k+1} = u_free + c S^-1 F^T lambda from the precomputed responses is checked against a dense solve of the
whole step with the step's forces applied, assembled here from M and K (not from the scheme's S); the gaps
it returns against the gaps of the new displacement; the LCP skipped exactly when nothing can touch; the
Delassus check (thesis Theorem 1: the symmetric part must be positive definite). W = E^T S^-1 E against a
dense solve and the LCP solvers themselves are in tests/contact/test_lcp.py.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest
from conftest import REPO
from mpi4py import MPI

from impact_fenicsx.config.scene import load_scene
from impact_fenicsx.contact import ContactError
from impact_fenicsx.physics import forms
from impact_fenicsx.run.simulation import ImpactSimulation
from impact_fenicsx.solve.linear import check_delassus

COARSE = REPO / "scenes" / "coarse.toml"
COMM = MPI.COMM_WORLD
CASES = {
    "thesis": ["contact.scheme=thesis"],
    "redistributed": ["contact.scheme=redistributed"],
    "redistributed_newmark": ["contact.scheme=redistributed_newmark"],
    "floor": ["contact.scheme=redistributed", "floor.model=elastic"],  # W = W_ball + W_floor
}


@contextmanager
def simulation(*overrides):
    sim = ImpactSimulation(load_scene(COARSE, ["time.cfl=8", *overrides]), COMM)
    try:
        sim.start()
        yield sim
    finally:
        sim.destroy()


def _advance(sim, steps: int) -> None:
    """Advance the run's step solver `steps` steps from where its loop state is."""
    st = sim.state
    for _ in range(steps):
        st.k += 1
        res = sim.solver.advance(st.k, st.k * sim.plan.dt, st.lam, st.g)
        st.lam[:], st.g[:] = res.lam, res.gaps


def _dense(A, free: bool = False) -> np.ndarray:
    """The entries of a (serial) PETSc matrix; `free`: destroy A after."""
    D = A.convert("dense")
    out = D.getDenseArray().copy()
    D.destroy()
    if free:
        A.destroy()
    return out


def _bc_dofs(body) -> np.ndarray:
    return np.concatenate([bc.dof_indices()[0] for bc in body.bcs])


@pytest.mark.skipif(COMM.size > 1, reason="a dense solve of the whole step: one rank")
@pytest.mark.parametrize("case", list(CASES))
def test_the_superposed_step_is_a_direct_solve_with_the_contact_forces(case):
    """At a mid-impact step (5 candidates in contact), u^{k+1} of each body equals the solution of its step
    with the forces lambda^{k+1} that the step returned, by numpy's dense solve of the matrix assembled here:

        impulse schemes   (M + h^2/4 K) x = M (u + h v) - h^2/4 K u + h^2/2 F^T lambda,
        Newmark           (K + 4/h^2 M) x = 4/h^2 M (u + h v) + M a^k + F^T lambda,

    M the consistent mass (assembled here) or the redistributed lumped one, F^T lambda the candidates' unit
    upward forces (ball) and the floor's weights, downward, taken from the contact surface's rows. Two direct
    solves of a system of condition 5e3-6e3 (measured) are each good to cond eps |u| in the worst case, and
    |u| (the rigid motion) is 900 times the step's increment: 1.2e-9 of the increment, asserted 1e-8
    (measured 1e-13 to 4e-12). The gaps the step returns (A lambda + q, from the free gaps and the Delassus
    matrix) are the new displacement's phi0 + sum_s G_s u_s to the round-off of those sums, a few eps |u|:
    asserted 1e-14 |u| (measured 2e-16 |u|).
    """
    with simulation(*CASES[case], "contact.solver=active_set") as sim:
        _advance(sim, 100)
        st = sim.state
        before = [{k: v.array.copy() for k, v in b.scheme.state_vectors().items()} for b in sim.bodies]
        res = sim.solver.advance(st.k + 1, (st.k + 1) * sim.plan.dt, st.lam, st.g)
        lam = res.lam.copy()
        assert np.count_nonzero(lam) == 5
        size = max(np.abs(b.scheme.u.array).max() for b in sim.bodies)
        increment = max(np.abs(b.scheme.u.array - old["u"]).max() for b, old in zip(sim.bodies, before, strict=True))
        for i, (body, old) in enumerate(zip(sim.bodies, before, strict=True)):
            s = body.scheme
            h = s.h
            K = _dense(body.K)
            if getattr(s, "m", None) is None:
                M = _dense(forms.assemble_matrix(forms.mass_form(body.V, body.material.density), body.bcs), free=True)
            else:
                M = np.diag(s.m.array)
            ft = np.zeros(K.shape[0])  # F^T lambda
            if i == 0:
                ft[sim.cand.local_dofs] = lam[sim.cand.slots]
            else:
                surf = sim.pair.surface  # serial: global dofs are local ones
                np.add.at(ft, surf.global_dofs, -surf.weights * lam[surf.rows])
            u, v = old["u"], old["v"]
            if s.impulse:
                A = M + h * h / 4.0 * K
                b = M @ (u + h * v) - h * h / 4.0 * (K @ u) + h * h / 2.0 * ft
            else:
                A = K + 4.0 / (h * h) * M
                b = 4.0 / (h * h) * (M @ (u + h * v)) + old["Ma"] + ft
            free = np.setdiff1d(np.arange(K.shape[0]), _bc_dofs(body))
            x = np.zeros_like(b)
            x[free] = np.linalg.solve(A[np.ix_(free, free)], b[free])
            assert np.abs(s.u.array - x).max() <= 1e-8 * increment, body.name
            assert np.abs(s.u.array[_bc_dofs(body)]).max() == 0.0  # u_r = 0 on the axis (and the clamp)
        gaps = sim.pair.phi0 + sim.cand.gather(sim.ball.scheme.u.array, np.zeros(sim.pair.n))
        if sim.floor is not None:
            gaps += sim.pair.surface.gaps_from(sim.floor.scheme.u.array, np.zeros(sim.pair.n))
        assert np.abs(res.gaps - gaps).max() <= 1e-14 * size


@pytest.mark.parallel
@pytest.mark.parametrize("case", ["thesis", "redistributed_newmark", "floor"])
def test_the_returned_gaps_are_those_of_the_new_displacement_at_every_step(case):
    """Over a whole drop (about 230 steps, the default TAO solver), the step's certificate: the gaps it returns
    (A lambda + q) are phi0 + sum_s G_s u_s^{k+1} read from the displacements, to 1e-13 of the candidates'
    largest displacement (the round-off of those sums; measured 1e-15); lambda >= 0; the gaps >= -(the LCP
    residual); and the residual within the LCP's bound contact.tol max|q| sqrt(max A_ii / min A_ii) (its
    tolerance is set in Jacobi-scaled variables; TAO stops far inside it, measured 1e-7 of it)."""
    with simulation(*CASES[case]) as sim:
        st, n = sim.state, sim.pair.n
        A = sim.solver.A
        stretch = float(np.sqrt(np.diag(A).max() / np.diag(A).min()))
        nsteps = int(1.1 * sim.plan.hertz["contact_time"] / sim.plan.dt)
        rows = []
        for _ in range(nsteps):
            st.k += 1
            res = sim.solver.advance(st.k, st.k * sim.plan.dt, st.lam, st.g)
            gaps = sim.pair.phi0 + sim.cand.gather(sim.ball.scheme.u.array_r, np.zeros(n))
            if sim.floor is not None:
                gaps += sim.pair.surface.gaps_from(sim.floor.scheme.u.array_r, np.zeros(n))
            rows.append((np.abs(res.gaps - gaps).max(), res.lam.copy(), res.gaps.copy(), res.lcp_residual,
                         res.lcp_solved, float(np.abs(sim.pair.phi0 - gaps).max()), np.abs(sim.solver.q).max()))
            st.lam[:], st.g[:] = res.lam, res.gaps
        reach = max(r[5] for r in rows)  # the largest displacement of a candidate (the rigid motion's)
        assert sum(r[4] for r in rows) > 100  # the LCP was solved at many steps
        for gap_err, lam, g, residual, _, _, q_max in rows:
            assert gap_err <= 1e-13 * reach
            assert lam.min() >= 0.0
            assert g.min() >= -residual - 1e-13 * reach
            assert residual <= sim.scene.contact.tol * q_max * stretch


@pytest.mark.parallel
def test_the_lcp_is_skipped_only_while_nothing_can_touch_and_no_force_was_active():
    """Moving away from the floor (the drop with the velocity reversed): every free gap is positive, so no
    LCP is solved, the forces are zero and the gaps are the free ones; u^{k+1} is the free step. With a force
    still active from the last step (lam > 0 passed in) the same step solves the LCP, which releases it
    (lambda = 0: the free gaps are positive)."""
    with simulation("contact.scheme=redistributed") as sim:
        sim.scheme.v.scale(-1.0)  # upward at 2 m/s
        st, n = sim.state, sim.pair.n
        for _ in range(3):
            st.k += 1
            res = sim.solver.advance(st.k, st.k * sim.plan.dt, st.lam, st.g)
            gaps = sim.pair.phi0 + sim.cand.gather(sim.scheme.u.array_r, np.zeros(n))
            assert not res.lcp_solved and res.lcp_iterations == 0
            assert not res.lam.any()
            assert res.gaps.min() > 0.0
            # the free gaps: the candidates' displacement (up to the round-off of phi0 + u, 1e-21 m)
            assert np.abs(res.gaps - gaps).max() <= 1e-15 * np.abs(sim.pair.phi0).max()
            u_free = sim.scheme.u_free.array_r
            assert np.array_equal(sim.scheme.u.array_r, u_free)  # correct(None): nothing added
            st.lam[:], st.g[:] = res.lam, res.gaps
        st.k += 1
        res = sim.solver.advance(st.k, st.k * sim.plan.dt, np.ones(n), st.g)
        assert res.lcp_solved
        assert not res.lam.any()


@pytest.mark.parallel
def test_the_delassus_check_symmetrises_and_refuses_an_indefinite_symmetric_part():
    """check_delassus: a lumped operator's W is symmetric up to the KSP's tolerance and is returned exactly
    symmetric, (W + W^T) / 2; a consistent operator's W is returned as it is; the LCP is uniquely solvable
    when the symmetric part of W is positive definite (thesis Theorem 1), so W = [[1, 3], [0, 1]], whose
    eigenvalues are both 1 but whose symmetric part has the eigenvalue -1/2, is refused, as are an
    indefinite and a singular symmetric W."""
    rng = np.random.default_rng(4)
    B = rng.normal(size=(6, 6))
    spd = B @ B.T + 6.0 * np.eye(6)
    noisy = spd + 1e-12 * rng.normal(size=(6, 6))
    out = check_delassus(noisy.copy(), symmetric=True)
    assert np.array_equal(out, out.T)
    np.testing.assert_allclose(out, 0.5 * (noisy + noisy.T), rtol=0, atol=1e-15 * np.abs(spd).max())
    skew = spd + np.triu(np.ones((6, 6)), 1)  # a non-symmetric W with a positive definite symmetric part
    assert np.array_equal(check_delassus(skew.copy(), symmetric=False), skew)
    # W = [[1, 3], [0, 1]] has the eigenvalues 1, 1: the check must judge its symmetric part [[1, 1.5], [1.5, 1]]
    # instead, and name that part's smallest eigenvalue, 1 - 3/2 = -1/2 (eigvalsh of a 2x2: exact to rounding),
    # whether W is symmetrised first or not
    for symmetric in (False, True):
        with pytest.raises(ContactError, match=r"smallest eigenvalue -5\.000e-01"):
            check_delassus(np.array([[1.0, 3.0], [0.0, 1.0]]), symmetric=symmetric)
    for bad in (np.array([[1.0, 3.0], [0.0, 1.0]]), np.diag([1.0, -1e-3]), np.array([[1.0, 1.0], [1.0, 1.0]])):
        with pytest.raises(ContactError, match="not positive definite"):
            check_delassus(bad, symmetric=False)


@pytest.mark.parallel
@pytest.mark.parametrize("operator", ["lumped", "consistent"])
def test_the_step_keeps_the_delassus_matrix_symmetric_only_for_the_lumped_operator(operator):
    """F = G for the lumped operator (the force along the gap's gradient): W = G S^-1 G^T is symmetric and the
    step keeps it exactly so; the thesis's consistent operator (eq. 3.3) has F != G, so W is not symmetric
    (its asymmetry is of order one: measured 0.8 of its largest entry) and is kept as it is.
    A = c W with c = h^2/2 (thesis scheme)."""
    with simulation("contact.scheme=thesis", f"contact.operator={operator}", "contact.solver=active_set") as sim:
        W, A, h = sim.solver.W, sim.solver.A, sim.scheme.h
        asym = np.abs(W - W.T).max() / np.abs(W).max()
        if operator == "lumped":
            assert asym == 0.0
        else:
            assert asym > 1e-3
        np.testing.assert_allclose(A, 0.5 * h * h * W, rtol=1e-15, atol=0.0)
