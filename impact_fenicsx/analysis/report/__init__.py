"""The run report: PNG figures of the thesis's chapter 4 and report.md / report.html in the run folder.

Built from the files a run leaves (summary.json, history.csv and, when stresses were computed,
stress_history.csv and stress_snapshots.npz), so `python3 run.py report DIR` rebuilds it without rerunning.
Curves are drawn off screen with matplotlib (Agg); the stress wave on the (mirrored) half disk with pyvista,
which needs an X server, so it runs in a subprocess under `xvfb-run -a`; if that fails the figure is drawn
with matplotlib instead and the report says so. Plain side effects on rank 0 only.

Hertz values come from `hertz.py`: the impact (Johnson sec. 11.4, with the combined modulus of ball and
floor when the floor deforms) and, at the simulated contact radius and force of each moment (thesis
sec. 3.5), the pressure (1.53) and the subsurface field (1.55-1.60).

For a j2 (elastoplastic) ball or floor (issue 11) the report adds, from history.csv and plastic_snapshots.npz:
the force-approach hysteresis loop beside Hertz and Thornton 1997 (J. Appl. Mech. 64:383, `thornton.py`)
with Johnson's first yield (sec. 6.2); the equivalent plastic strain at the snapshot times; the residual
stress after separation; restitution, dent and first yield against Thornton and Johnson; and the plastic
work of the coupled model beside the thesis's Perzyna estimate (sec. 4.3, eq. 4.8 on the Hertz field over
mu). Every run gets the energy partition over time (the ledger's terms over the initial energy), which
for a deformable floor (issue 13) shows the floor's kinetic and elastic energy and the absorbed energy.

The package, one module per concern: `run_data` (the run folder loaded, the thesis's numbers, the figure names),
`theory` (Hertz's field and the quasi-static first yield and Perzyna integral over a contact), `figures` (the
matplotlib figures), `wave_view` (the stress wave, pyvista in a subprocess), `view3d` (a 3D run's contact
pressure map from contact_patch.npz and its von Mises stress from fields.xdmf, pyvista in a subprocess),
`tables` (the rows of the tables) and `writer` (report.md and report.html). Their public names are importable
from here. A 3D run (summary.json's `kinematics` = "3d", issue 17) gets the energy and force figures, the two
3D figures and its model's numbers; the axisymmetric stress figures are left out. A run with Coulomb friction
(issue 18, history.csv's tangential_force) gets `friction`'s figure of the tangential force beside mu F, the
stick fraction and the energies, the stick/slip map where contact_patch.npz holds per-node stick flags (for the
axisymmetric run the stick radius c against time, fig_stick_radius.png), and a
table of the rebound (e_t, angles, spin, psi1 / psi2, friction loss) beside the rigid body and Maw et al. 1976.
"""

from __future__ import annotations

from .run_data import (  # noqa: F401
    FIGURES,
    PLASTIC_OUTLINE,
    PRESSURE_TIMES,
    THESIS,
    US,
    ReportError,
    RunData,
)
from .theory import (  # noqa: F401
    hertz_first_yield,
    hertz_p0,
    hertz_perzyna_integral,
    hertz_volume_integrals,
)
from .figures import (  # noqa: F401
    PARTITION_TERMS,
    STATE_COLUMNS,
    energy_partition,
    fig_contours,
    fig_energy,
    fig_energy_partition,
    fig_force,
    fig_hysteresis,
    fig_max_shear,
    fig_perzyna,
    fig_plastic_zone,
    fig_pressure,
    fig_pressure_rt,
    fig_residual_stress,
)
from .friction import (  # noqa: F401
    FRICTION_HEADER,
    fig_friction,
    fig_stick_radius,
    fig_stick_slip,
    friction_rows,
    loading_stick_ratio,
    maw_psi2,
    rigid_body_rebound,
)
from .wave_view import (  # noqa: F401
    fig_wave,
    fig_wave_matplotlib,
    render_wave_pyvista,
)
from .view3d import (  # noqa: F401
    fig_contact_patch,
    fig_stress_3d,
    tet_von_mises,
)
from .tables import (  # noqa: F401
    PERZYNA_HEADER,
    PLASTIC_HEADER,
    RECOVERY_HEADER,
    comparison_rows,
    floor_rows,
    model_rows,
    permanent_approach,
    perzyna_rows,
    plastic_work,
    plasticity_rows,
    recovery_rows,
)
from .writer import (  # noqa: F401
    build,
    build_report,
)

__all__ = [
    "FIGURES",
    "FRICTION_HEADER",
    "PARTITION_TERMS",
    "PERZYNA_HEADER",
    "PLASTIC_HEADER",
    "PLASTIC_OUTLINE",
    "PRESSURE_TIMES",
    "RECOVERY_HEADER",
    "ReportError",
    "RunData",
    "STATE_COLUMNS",
    "THESIS",
    "US",
    "build",
    "build_report",
    "comparison_rows",
    "energy_partition",
    "fig_contours",
    "fig_energy",
    "fig_contact_patch",
    "fig_energy_partition",
    "fig_force",
    "fig_friction",
    "fig_hysteresis",
    "fig_max_shear",
    "fig_perzyna",
    "fig_plastic_zone",
    "fig_pressure",
    "fig_pressure_rt",
    "fig_residual_stress",
    "fig_stick_radius",
    "fig_stick_slip",
    "fig_stress_3d",
    "fig_wave",
    "fig_wave_matplotlib",
    "floor_rows",
    "friction_rows",
    "hertz_first_yield",
    "hertz_p0",
    "hertz_perzyna_integral",
    "hertz_volume_integrals",
    "loading_stick_ratio",
    "maw_psi2",
    "model_rows",
    "permanent_approach",
    "perzyna_rows",
    "plastic_work",
    "plasticity_rows",
    "recovery_rows",
    "render_wave_pyvista",
    "rigid_body_rebound",
    "tet_von_mises",
]
