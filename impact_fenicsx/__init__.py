"""impact_fenicsx: finite element simulation of a ball striking a rigid foundation.

Axisymmetric linear elastodynamics (DOLFINx 0.9 / PETSc) with Signorini contact solved as a linear
complementarity problem each step, after Dill (2016), "Numerical simulation of the impact of a steel ball
with a rigid foundation", PhD thesis, University of Iowa. SI units throughout.
"""

__version__ = "0.1.0"
