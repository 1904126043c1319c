"""impact_fenicsx: finite element simulation of a ball striking a rigid foundation.

Axisymmetric linear elastodynamics (DOLFINx 0.9 / PETSc) with Signorini contact solved as a linear
complementarity problem each step, after Dill (2016), "Numerical simulation of the impact of a steel ball
with a rigid foundation", PhD thesis, University of Iowa. SI units throughout.

The Python API (api.py; examples/tutorial.py shows it at work):

    import impact_fenicsx
    result = impact_fenicsx.simulate("scenes/coarse.toml", ball__speed=3.0)   # .summary, .history, .out
    table = impact_fenicsx.sweep("scenes/coarse.toml", {"ball.speed": [1.0, 2.0]})  # .rows, .column(name)

`impact_fenicsx.sweep` is the sweep sub-package (sweep/: cases, engine, table, plots), which called is the
API's sweep(). Both are loaded on first use only: every module of the package runs this file, and the
configuration and the solver rooms must not import the run (tests/test_architecture.py's walls; checked at run
time by tests/test_api.py).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"
__all__ = ["Result", "SweepResult", "__version__", "simulate", "sweep"]

_API = ("Result", "SweepResult", "simulate")


def __getattr__(name: str) -> Any:
    # by name on first use (importlib): a plain import, even inside this function, would count as an import of
    # the run by every room in tests/test_architecture.py, which reads the imports of each function too
    if name in _API:
        return getattr(importlib.import_module(f"{__name__}.api"), name)
    if name == "sweep":  # the sub-package, callable (sweep/__init__.py)
        return importlib.import_module(f"{__name__}.sweep")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API) | {"sweep"})
