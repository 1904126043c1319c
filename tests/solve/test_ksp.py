"""The step's linear solver and PETSc's options (solve/ksp.py) on a small step matrix.

S = M + h^2/4 K of a 4 x 4 rectangle touching the axis (BAIJ, 50 dofs, as the schemes assemble it). Checked:
the options a run sets are defaults that the command line overrides and that are removed again; PETSc's
reason names (values from the PETSc manual); a solve out of iterations raises with its reason; the KSP and
preconditioner make_step_ksp sets up for direct, AIJ-only and command-line choices, in serial and on 2 ranks.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

from impact_fenicsx.errors import SolverError
from impact_fenicsx.physics import forms
from impact_fenicsx.solve.ksp import OptionsScope, check_ksp, make_step_ksp, reason_name

# collective throughout: also run under mpirun -n 2 (.ci/run)
pytestmark = pytest.mark.parallel

COMM = MPI.COMM_WORLD
RHO, LMBDA, MU = 7850.0, 121e9, 80.8e9
H = 2e-7  # s: 8 h/c_L of the 0.5 mm cells, as the coarse tests run
PREFIX = "kspt_"  # an options prefix no run uses


def _cfg(ksp_type="preonly", pc_type="lu", rtol=1e-10, atol=1e-50, max_it=10000):
    return SimpleNamespace(ksp_type=ksp_type, pc_type=pc_type, rtol=rtol, atol=atol, max_it=max_it)


@pytest.fixture(scope="module")
def step_matrix():
    from dolfinx import mesh

    msh = mesh.create_rectangle(COMM, [np.array([0.0, -1e-3]), np.array([2e-3, 1e-3])], [4, 4],
                                mesh.CellType.triangle)
    V = forms.vector_space(msh, 1)
    axis = mesh.locate_entities_boundary(msh, 1, lambda x: np.isclose(x[0], 0.0))
    bcs = [forms.axis_condition(V, axis)]
    S = forms.assemble_matrix(forms.combined_form(V, RHO, 1.0, H * H / 4 * LMBDA, H * H / 4 * MU), bcs, 1.0)
    yield S
    S.destroy()


@pytest.fixture
def options():
    """Options this test puts into PETSc's database as a user would (the command line), removed after it."""
    opts = PETSc.Options()
    given = []

    def give(key, value):
        opts.setValue(key, value)
        given.append(key)

    yield give
    for key in given:
        opts.delValue(key)


def _solve(ksp, S):
    """Solve S x = b for a b that is the same on any partition; returns the relative residual |S x - b| / |b|."""
    x, b = S.createVecs()
    lo, hi = b.getOwnershipRange()
    b.array[:] = np.sin(np.arange(lo, hi) + 1.0)
    x.set(0.0)
    ksp.solve(b, x)
    r = b.duplicate()
    S.mult(x, r)
    r.axpy(-1.0, b)
    rel = r.norm() / b.norm()
    for vec in (x, b, r):
        vec.destroy()
    return rel


def test_options_scope_sets_defaults_only_where_the_user_gave_none_and_removes_only_its_own(options):
    opts = PETSc.Options()
    options(f"{PREFIX}user_key", "7")
    scope = OptionsScope()
    try:
        scope.set_default(f"{PREFIX}user_key", "1")  # the user's value stands, and is not the scope's
        scope.set_default(f"{PREFIX}own_key", "2")
        assert opts.getString(f"{PREFIX}user_key") == "7"
        assert opts.getString(f"{PREFIX}own_key") == "2"
        assert scope.keys == [f"{PREFIX}own_key"]
    finally:
        scope.clear()
    assert not opts.hasName(f"{PREFIX}own_key")
    assert opts.getString(f"{PREFIX}user_key") == "7"
    assert scope.keys == []


def test_reason_names_are_petscs():
    """The integers of PETSc's manual pages: KSP_DIVERGED_MAX_IT = -3 (KSP_DIVERGED_ITS before 3.20),
    KSP_CONVERGED_RTOL = 2, SNES_DIVERGED_MAX_IT = -5, TAO_DIVERGED_MAXITS = -2; an unknown value is itself."""
    assert reason_name(PETSc.KSP.ConvergedReason, -3) == "DIVERGED_MAX_IT"
    assert reason_name(PETSc.KSP.ConvergedReason, 2) == "CONVERGED_RTOL"
    assert reason_name(PETSc.SNES.ConvergedReason, -5) == "DIVERGED_MAX_IT"
    assert reason_name(PETSc.TAO.ConvergedReason, -2) == "DIVERGED_MAXITS"
    assert reason_name(PETSc.KSP.ConvergedReason, 12345) == "12345"


def test_a_solve_out_of_iterations_raises_with_its_reason(step_matrix):
    """CG with Jacobi stopped after 2 iterations at rtol 1e-12 (the 50-dof system needs tens): SolverError with
    the prefix, what was solved, PETSc's reason, the iterations and the residual. Allowed enough iterations
    the same solve passes check_ksp, to its tolerance: CG stops on the preconditioned residual, which differs
    from the true one by Jacobi's scaling, so the true relative residual is asserted within 100 rtol
    (measured 2.7e-12 at rtol 1e-12, 36 iterations)."""
    scope = OptionsScope()
    ksp, aij = make_step_ksp(step_matrix, _cfg("cg", "jacobi", rtol=1e-12, max_it=2), COMM, scope, PREFIX)
    try:
        _solve(ksp, step_matrix)
        with pytest.raises(SolverError, match=rf"linear solver \({PREFIX}\) did not converge in the test solve: "
                                              r"DIVERGED_MAX_IT after 2 iterations, residual \d\.\d{3}e[-+]\d+"):
            check_ksp(ksp, "the test solve")
        ksp.setTolerances(max_it=1000)
        rel = _solve(ksp, step_matrix)
        check_ksp(ksp, "the test solve")
        assert ksp.getConvergedReason() > 0 and ksp.getIterationNumber() > 2
        assert rel <= 100.0 * 1e-12
    finally:
        ksp.destroy()
        assert aij is None
        scope.clear()


def test_a_direct_step_ksp(step_matrix):
    """The default [solver] (preonly, LU): on one rank LU itself (nested dissection) on the BAIJ matrix; on
    several ranks, the whole small system factorised on every rank (PCREDUNDANT with an inner LU and nested
    dissection, put into the database as defaults by the run's scope, and gone when it is cleared). No AIJ
    copy; no initial guess (a direct solve ignores it); the relative residual is LU's round-off, a small
    multiple of eps for a backward stable factorisation whatever cond(S) (9e5 here, with the unit diagonal
    of the axis rows): asserted 1e-12, measured 3e-16."""
    opts = PETSc.Options()
    scope = OptionsScope()
    ksp, aij = make_step_ksp(step_matrix, _cfg(), COMM, scope, PREFIX)
    try:
        assert aij is None
        assert ksp.getType() == "preonly" and not ksp.getInitialGuessNonzero()
        pc = ksp.getPC()
        if COMM.size == 1:
            assert pc.getType() == "lu" and scope.keys == []
        else:
            assert pc.getType() == "redundant"
            assert sorted(scope.keys) == [f"{PREFIX}redundant_pc_factor_mat_ordering_type",
                                          f"{PREFIX}redundant_pc_type"]
            assert opts.getString(f"{PREFIX}redundant_pc_type") == "lu"
            assert opts.getString(f"{PREFIX}redundant_pc_factor_mat_ordering_type") == "nd"
        assert _solve(ksp, step_matrix) <= 1e-12
        check_ksp(ksp, "the direct solve")
    finally:
        ksp.destroy()
        scope.clear()
    assert not opts.hasName(f"{PREFIX}redundant_pc_type")


@pytest.mark.parametrize("cfg", [_cfg("cg", "gamg", rtol=1e-9, atol=1e-40, max_it=321), _cfg("preonly", "cholesky")],
                         ids=["cg-gamg", "cholesky"])
def test_preconditioners_that_need_the_point_format_get_an_aij_copy(step_matrix, cfg):
    """GAMG and Cholesky work on AIJ: the KSP's operator is a converted copy (returned for the caller to free),
    S is marked symmetric, the scene's tolerances are set, and an iterative KSP starts from the previous
    solution (the initial guess is nonzero). The solve reaches its tolerance: the true relative residual within
    100 rtol for CG (it stops on the preconditioned norm; measured 5.8e-10 at rtol 1e-9), 1e-12 for Cholesky
    (backward stable; measured 4e-16)."""
    scope = OptionsScope()
    ksp, aij = make_step_ksp(step_matrix, cfg, COMM, scope, PREFIX)
    try:
        assert aij is not None and "aij" in aij.getType() and "baij" not in aij.getType()
        assert ksp.getOperators()[0].handle == aij.handle
        assert step_matrix.isSymmetricKnown() == (True, True)
        iterative = cfg.ksp_type != "preonly"
        assert ksp.getInitialGuessNonzero() == iterative
        if iterative:
            rtol, atol, _, max_it = ksp.getTolerances()
            assert (rtol, atol, max_it) == (cfg.rtol, cfg.atol, cfg.max_it)
        rel = _solve(ksp, step_matrix)
        check_ksp(ksp, cfg.pc_type)
        assert rel <= (100.0 * cfg.rtol if iterative else 1e-12)
    finally:
        ksp.destroy()
        aij.destroy()
        scope.clear()


def test_the_command_line_wins_over_the_scene(step_matrix, options):
    """-kspt_ksp_type cg -kspt_pc_type jacobi against a scene's preonly/LU: the KSP is CG with Jacobi (no
    redundant LU on 2 ranks: the user chose), and, being iterative, starts from the previous solution. A
    command-line -kspt_pc_type gamg gets the AIJ copy even though the scene asked for LU (the choice is read
    from the database before the conversion)."""
    options(f"{PREFIX}ksp_type", "cg")
    options(f"{PREFIX}pc_type", "jacobi")
    scope = OptionsScope()
    ksp, aij = make_step_ksp(step_matrix, _cfg(), COMM, scope, PREFIX)
    try:
        assert (ksp.getType(), ksp.getPC().getType()) == ("cg", "jacobi")
        assert ksp.getInitialGuessNonzero()
        assert aij is None and scope.keys == []
    finally:
        ksp.destroy()
        scope.clear()
    options(f"{PREFIX}pc_type", "gamg")
    ksp, aij = make_step_ksp(step_matrix, _cfg(), COMM, scope, PREFIX)
    try:
        assert ksp.getPC().getType() == "gamg"
        assert aij is not None and ksp.getOperators()[0].handle == aij.handle
    finally:
        ksp.destroy()
        if aij is not None:
            aij.destroy()
        scope.clear()


def test_a_direct_solver_from_the_command_line_is_set_up_as_one(step_matrix, options):
    """-kspt_ksp_type preonly -kspt_pc_type lu against a scene's CG/Jacobi: a factorisation, with MUMPS on
    2 ranks (PETSc's own LU is serial only), solving to round-off (1e-12; the scene's choice would not)."""
    options(f"{PREFIX}ksp_type", "preonly")
    options(f"{PREFIX}pc_type", "lu")
    scope = OptionsScope()
    ksp, aij = make_step_ksp(step_matrix, _cfg("cg", "jacobi", rtol=1e-3), COMM, scope, PREFIX)
    try:
        pc = ksp.getPC()
        assert (ksp.getType(), pc.getType()) == ("preonly", "lu") and aij is None
        if COMM.size > 1:
            assert pc.getFactorSolverType() == "mumps"
        assert _solve(ksp, step_matrix) <= 1e-12
        check_ksp(ksp, "the command line's direct solve")
    finally:
        ksp.destroy()
        scope.clear()
