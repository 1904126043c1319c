"""The files of one run folder, loaded (summary.json, history.csv, the stress and plastic files), with the
thesis's own numbers and the figure names the report uses."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ...elastic_constants import lame_from_young, p_wave_speed
from ...files import read_csv
from .. import hertz, thornton

#: What the thesis reports for its run (Dill 2016, ch. 4).
THESIS = {
    "contact_time": 45e-6,  # s, "about 45 us" (sec. 4.2)
    "wave_speed": 5625.0,  # m/s (sec. 4.2, Fig. 4.2)
    "plastic_energy_rate_integral": -1.25e4,  # J Pa s: "-1.25e4 / mu joules" (sec. 4.3)
    "plastic_energy_range": (-0.125, -0.0125),  # J for mu in [1e5, 1e6] Pa s
    "energy_initial": 0.068,  # J
    "yield": "exceeded at 2 m/s (Fig. 4.5)",
}
PRESSURE_TIMES = (2.6e-6, 5e-6, 10e-6, 15e-6, 22e-6, 30e-6, 38e-6)  # s, Fig. 4.3 profiles
FIGURES = {
    "energy": ("fig_energy.png", "Energies over time (thesis Fig. 4.1)"),
    "force": ("fig_force.png", "Contact force against Hertz's force-time history"),
    "wave": ("fig_stress_wave.png", "Stress wave after impact (thesis Fig. 4.2)"),
    "pressure": ("fig_pressure_profiles.png",
                 "Contact pressure against Hertz at the simulated radius (Fig. 4.3)"),
    "pressure_rt": ("fig_pressure_rt.png", "Contact pressure over r and t (thesis Fig. 4.4)"),
    "max_shear": ("fig_max_shear.png", "Maximum shear stress against the yield level (thesis Fig. 4.5)"),
    "contours": ("fig_max_shear_contours.png", "Max shear contours, simulation beside Hertz (Figs. 4.6-4.7)"),
    "perzyna": ("fig_perzyna.png", "Perzyna plastic energy rate times mu (thesis Fig. 4.8)"),
    "hysteresis": ("fig_hysteresis.png", "Contact force against approach beside Hertz and Thornton 1997"),
    "energy_partition": ("fig_energy_partition.png", "Energy partition over time, fractions of the initial energy"),
    "plastic_zone": ("fig_plastic_zone.png", "Equivalent plastic strain near the contact at the snapshot times"),
    "residual": ("fig_residual_stress.png", "Residual stress after separation"),
    "patch": ("fig_contact_patch.png", "3D contact pressure on the floor plane beside Hertz"),
    "stress_3d": ("fig_stress_3d.png", "3D von Mises stress near the south pole at the peak force"),
    "friction": ("fig_friction.png", "Tangential force beside mu F, the stick fraction and the energy partition"),
    "stick_slip": ("fig_stick_slip.png", "Stick and slip zones on the contact patch"),
    "stick_radius": ("fig_stick_radius.png", "Stick radius c against the contact radius a over time (axisymmetric)"),
}
#: Plastic strain at the outline of the plastic zone drawn in the figures (or half the maximum, if smaller).
PLASTIC_OUTLINE = 1e-4
US = 1e6  # s -> us for axes


class ReportError(RuntimeError):
    """The run folder lacks what the report needs."""


class RunData:
    """The files of one run folder, loaded."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        summary = self.folder / "summary.json"
        hist = self.folder / "history.csv"
        if not summary.exists() or not hist.exists():
            raise ReportError(f"{self.folder} is not a finished run folder "
                              "(needs summary.json and history.csv)")
        self.summary = json.loads(summary.read_text())
        self.history = read_csv(hist)
        self.scene = self.summary.get("scene", {})
        ball = self.scene.get("ball", {})
        self.radius = float(ball.get("radius", 0.01))
        self.density = float(ball.get("density", 7850.0))
        if "lame_lambda" in ball:
            self.youngs, self.nu = hertz.lame_to_young_poisson(ball["lame_lambda"], ball["lame_mu"])
        else:
            self.youngs, self.nu = float(ball["youngs_modulus"]), float(ball["poisson_ratio"])
        self.wave_speed = p_wave_speed(*lame_from_young(self.youngs, self.nu), self.density)
        self.yield_strength = float(ball.get("yield_strength", 2e9))
        self.model = str(ball.get("model", "elastic"))
        self.viscosity = float(ball.get("viscoplastic_viscosity") or 0.0)  # Pa s, Perzyna's mu
        floor = self.scene.get("floor") or {}
        self.floor = floor if floor.get("model", "rigid") != "rigid" else None  # the [floor] section, if it deforms
        self.floor_youngs = self.floor_nu = None
        if self.floor is not None:  # material keys left out take the ball's values (config/scene.py)
            if floor.get("youngs_modulus") is not None:
                self.floor_youngs, self.floor_nu = float(floor["youngs_modulus"]), float(floor["poisson_ratio"])
            elif floor.get("lame_lambda") is not None:
                self.floor_youngs, self.floor_nu = hertz.lame_to_young_poisson(floor["lame_lambda"],
                                                                               floor["lame_mu"])
            else:
                self.floor_youngs, self.floor_nu = self.youngs, self.nu
        self.e_star = hertz.combined_modulus(self.youngs, self.nu, self.floor_youngs, self.floor_nu)
        self.mass = hertz.sphere_mass(self.radius, self.density)
        self.floor_mass = self.floor_radius = None  # a free floor's mass, a spherical one's radius (Scene)
        if self.floor is not None and floor.get("support") == "free":
            rho_f = float(floor.get("density") or self.density)
            if floor.get("shape") == "sphere":
                self.floor_radius = float(floor["radius"])
                self.floor_mass = hertz.sphere_mass(self.floor_radius, rho_f)
            else:
                self.floor_mass = math.pi * float(floor["radius"]) ** 2 * float(floor["thickness"]) * rho_f
        v = float(self.summary.get("impact_speed") or 0.0)
        self.speed = v
        self.impact = hertz.HertzImpact(self.radius, self.density, self.youngs, self.nu, v,
                                        floor_youngs_modulus=self.floor_youngs, floor_poisson_ratio=self.floor_nu,
                                        floor_mass=self.floor_mass, floor_radius=self.floor_radius) if v > 0 else None
        ps = self.folder / "plastic_snapshots.npz"
        self.plastic = dict(np.load(ps, allow_pickle=False)) if ps.exists() else None
        sh = self.folder / "stress_history.csv"
        sn = self.folder / "stress_snapshots.npz"
        self.stress = read_csv(sh) if sh.exists() else None
        self.snapshots = dict(np.load(sn, allow_pickle=False)) if sn.exists() else None
        # a 3D run (issue 17): the model, and the contact patch of run/monitors.py's ContactPatchMonitor
        self.kinematics = str(self.summary.get("kinematics") or "axisymmetric")
        cp = self.folder / "contact_patch.npz"
        self.patch = dict(np.load(cp, allow_pickle=False)) if cp.exists() and self.is_3d else None
        rc = self.folder / "stress_recovery_comparison.csv"
        self.recoveries = []  # (time, method, max shear, r, z, max von Mises, yield volume, Perzyna rate)
        if rc.exists():
            import csv

            with open(rc, encoding="utf-8") as fh:
                rows = list(csv.reader(fh))[1:]
            self.recoveries = [(float(r[0]), r[1], *map(float, r[2:])) for r in rows]

    @property
    def is_3d(self) -> bool:
        """True for a run of the 3D model (summary.json's kinematics)."""
        return self.kinematics == "3d"

    @property
    def is_plastic(self) -> bool:
        """True if the ball or the floor is a j2 body."""
        return self.model == "j2" or (self.floor is not None and self.floor.get("model") == "j2")

    def yielding_body(self) -> tuple[str, float, float] | None:
        """(name, yield strength Pa, Poisson's ratio) of the j2 body whose Hertz field yields first (the lower
        p0 = (p0/Y)(nu) Y at first yield, Johnson sec. 6.2), or None if neither body is j2."""
        bodies = []
        if self.model == "j2":
            bodies.append(("ball", self.yield_strength, self.nu))
        if self.floor is not None and self.floor.get("model") == "j2":
            y = self.floor.get("yield_strength")
            bodies.append(("floor", float(y) if y is not None else self.yield_strength, float(self.floor_nu)))
        if not bodies:
            return None
        return min(bodies, key=lambda b: thornton.first_yield_on_axis(b[2]).pressure_ratio * b[1])

    def thornton_model(self) -> thornton.ThorntonImpact | None:
        """Thornton 1997's model of this impact (p_y = 1.6 Y of the yielding body, E* of both bodies)."""
        body = self.yielding_body()
        if body is None or self.speed <= 0:
            return None
        return thornton.ThorntonImpact.from_ball(self.radius, self.density, self.youngs, self.nu, self.speed,
                                                 body[1], floor_youngs_modulus=self.floor_youngs,
                                                 floor_poisson_ratio=self.floor_nu, floor_mass=self.floor_mass,
                                                 floor_radius=self.floor_radius)

    def first_yield(self) -> thornton.FirstYieldContact | None:
        """Johnson's first yield of the Hertz field (`thornton.first_yield_contact`) for the yielding body."""
        body = self.yielding_body()
        if body is None:
            return None
        mass = self.mass if self.floor_mass is None else 1.0 / (1.0 / self.mass + 1.0 / self.floor_mass)
        radius = self.radius if self.floor_radius is None else 1.0 / (1.0 / self.radius + 1.0 / self.floor_radius)
        return thornton.first_yield_contact(radius, mass, self.e_star, body[2], body[1])

    def plastic_work_history(self) -> np.ndarray | None:
        """Plastic work (J) of the ball plus the floor at the history rows, or None if no body is j2."""
        cols = [c for c in ("plastic_work", "floor_plastic_work") if c in self.history]
        if not cols:
            return None
        return np.sum([self.history[c] for c in cols], axis=0)

    def first_plastic_row(self) -> dict[str, float] | None:
        """The run's first yield as history.csv resolves it: time, force and approach of the first row with
        plastic work > 0 (None if no row has any)."""
        wp = self.plastic_work_history()
        if wp is None:
            return None
        hit = np.flatnonzero(wp > 0.0)
        if hit.size == 0:
            return None
        i = int(hit[0])
        h = self.history
        return {"time": float(h["time"][i]), "force": float(h["contact_force"][i]),
                "approach": float(h["indentation"][i])}

    def snapshot(self, target: float):
        """(time, sigma (n, 4), contact force, contact radius) of the snapshot taken for `target`, or None."""
        s = self.snapshots
        if s is None:
            return None
        targets = s["snapshot_targets"]
        hit = np.flatnonzero(np.isclose(targets, target, rtol=0, atol=1e-12))
        if hit.size == 0:
            return None
        i = int(hit[0])
        return (float(s["snapshot_times"][i]), s[f"snapshot_{i}"], float(s["snapshot_contact_force"][i]),
                float(s["snapshot_contact_radius"][i]))
