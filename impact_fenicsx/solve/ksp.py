"""The linear solver of the implicit step (options prefix `step_`), and PETSc's reasons named.

The scene's [solver] values are defaults: -step_ksp_type, -step_pc_type, ... on the command line (or
PETSC_OPTIONS) override them. Options this module puts into PETSc's global database are recorded by an
`OptionsScope` and removed when the run ends, so that nothing leaks into the next run of the same process.
"""

from __future__ import annotations

from petsc4py import PETSc

from ..errors import SolverError

#: Largest system factorised whole on every rank in parallel (PCREDUNDANT), see make_step_ksp.
REDUNDANT_DIRECT_MAX_DOFS = 200_000


class OptionsScope:
    """Options set in PETSc's global database on behalf of a run, removed again by `clear()`."""

    def __init__(self) -> None:
        self.opts = PETSc.Options()
        self.keys: list[str] = []

    def set_default(self, key: str, value) -> None:
        """Set `key` unless the user gave it (command line, PETSC_OPTIONS)."""
        if not self.opts.hasName(key):
            self.opts.setValue(key, value)
            self.keys.append(key)

    def clear(self) -> None:
        for key in self.keys:
            self.opts.delValue(key)
        self.keys.clear()


def reason_name(enum, reason: int) -> str:
    """The name of a PETSc converged reason (KSP, SNES or TAO)."""
    names = {v: k for k, v in vars(enum).items() if isinstance(v, int)}
    return names.get(reason, str(reason))


def check_ksp(ksp: PETSc.KSP, what: str) -> None:
    """Raise with PETSc's reason when a KSP solve did not converge."""
    reason = ksp.getConvergedReason()
    if reason <= 0:
        raise SolverError(f"linear solver ({ksp.getOptionsPrefix()}) did not converge in {what}: "
                           f"{reason_name(PETSc.KSP.ConvergedReason, reason)} after {ksp.getIterationNumber()} "
                           f"iterations, residual {ksp.getResidualNorm():.3e}")


def make_step_ksp(S: PETSc.Mat, cfg, comm, scope: OptionsScope, prefix: str = "step_"):
    """One KSP and one preconditioner set-up for a constant S. Returns (ksp, S_aij or None).

    A direct factorisation uses nested dissection; in parallel, a matrix of up to REDUNDANT_DIRECT_MAX_DOFS dofs
    is factorised whole on every rank (PCREDUNDANT: each step gathers the right-hand side, about 20 kB on the
    thesis mesh), which measured twice as fast as MUMPS on 2 ranks here (12.3 s against 23.6 s for the thesis
    run); larger ones use MUMPS. Preconditioners that need the point (AIJ) format get a converted copy, which
    the caller destroys.

    Args:
        S: the step matrix; cfg: the scene's SolverConfig; comm: the communicator; scope: where the options
        set here are recorded.
    """
    ksp = PETSc.KSP().create(comm)
    ksp.setOptionsPrefix(prefix)
    S_aij = None
    opts = PETSc.Options()
    pc_name = opts.getString(f"{prefix}pc_type", cfg.pc_type)  # the command line wins over the scene
    if pc_name in ("gamg", "cholesky", "icc", "hypre", "ml"):  # these need the point (AIJ) format
        S.setOption(PETSc.Mat.Option.SYMMETRIC, True)
        S_aij = S = S.convert("aij", PETSc.Mat())
    ksp.setOperators(S)
    ksp.setType(cfg.ksp_type)
    pc = ksp.getPC()
    direct = pc_name in ("cholesky", "lu")
    if direct and comm.size > 1 and S.getSize()[0] <= REDUNDANT_DIRECT_MAX_DOFS \
            and not opts.hasName(f"{prefix}pc_type"):
        pc.setType("redundant")
        scope.set_default(f"{prefix}redundant_pc_type", pc_name)
        scope.set_default(f"{prefix}redundant_pc_factor_mat_ordering_type", "nd")
    else:
        pc.setType(pc_name)
        if direct and comm.size > 1:
            pc.setFactorSolverType("mumps")
        elif direct:
            pc.setFactorOrdering("nd")  # nested dissection: the least fill here
    ksp.setTolerances(rtol=cfg.rtol, atol=cfg.atol, max_it=cfg.max_it)
    ksp.setFromOptions()
    # the previous step is the initial guess (a direct solve ignores it)
    ksp.setInitialGuessNonzero(ksp.getType() != PETSc.KSP.Type.PREONLY)
    ksp.setUp()
    return ksp, S_aij
