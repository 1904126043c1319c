"""Parameter sweeps: one scene, the Cartesian product of `--vary` values, the cases spread over MPI.

    python3 run.py sweep SCENE.toml --vary ball.speed=0.25,0.5,1,2,5,10 [--vary KEY=V1,V2,...] [--set ...]
        [--ranks-per-case K] [--out DIR] [--force] [--quiet] [--retry-failed]
    mpirun -n N python3 run.py sweep ...

cases.py: the product, case folder names, the resolved scene of each case and its cost (pure Python);
engine.py: groups of K ranks, cases handed out biggest first through an MPI window, rerun and resume rules;
table.py: DIR/sweep.csv and DIR/sweep.md from the case folders; plots.py: the scalars against the first
varied key with Hertz or Thornton 1997 beside them; oblique.py: for a sweep over ball.angle with friction, e_t,
the spin and the rebound angles beside the rigid body, psi2(psi1) beside Maw et al. (issue 18).
"""

import sys
import types

from .cases import Case, SweepError, Vary, build_cases, parse_vary

__all__ = ["Case", "SweepError", "Vary", "build_cases", "parse_vary"]


class _SweepPackage(types.ModuleType):
    """This package, which called is the Python API's sweep (impact_fenicsx.api.sweep): `impact_fenicsx.sweep(...)`
    and `impact_fenicsx.sweep.engine` both work."""

    def __call__(self, *args, **kwargs):
        from ..api import sweep

        return sweep(*args, **kwargs)


sys.modules[__name__].__class__ = _SweepPackage
