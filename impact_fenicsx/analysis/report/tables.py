"""The report's tables as rows of strings: the run against Hertz and the thesis, the floor, plasticity
against Thornton 1997 and Johnson, the plastic work against the thesis's Perzyna estimate, the stress
recovery methods."""

from __future__ import annotations

import math

import numpy as np

from .. import perzyna, thornton
from .run_data import US, RunData
from .theory import hertz_first_yield, hertz_perzyna_integral, hertz_volume_integrals


def _fmt(x, unit="", scale=1.0, digits=4):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x * scale:.{digits}g}{(' ' + unit) if unit else ''}"


def comparison_rows(run: RunData) -> list[tuple[str, str, str, str]]:
    """(quantity, simulation, Hertz, thesis) rows of the report's table."""
    s = run.summary
    hz = s.get("hertz") or {}
    rows = [
        ("contact time", _fmt(s.get("contact_time"), "us", US), _fmt(hz.get("contact_time"), "us", US),
         "about 45 us"),
        ("peak contact force", _fmt(s.get("max_contact_force"), "kN", 1e-3),
         _fmt(hz.get("max_contact_force"), "kN", 1e-3), ""),
        ("max contact radius", _fmt(s.get("max_contact_radius"), "mm", 1e3),
         _fmt(hz.get("max_contact_radius"), "mm", 1e3), "0.7 mm (eq. 1.62)"),
        ("max indentation", _fmt(s.get("max_indentation"), "um", US),
         _fmt(hz.get("max_indentation"), "um", US), ""),
        ("restitution", _fmt(s.get("restitution"), digits=6), "1" if run.floor_mass is None else
         _fmt(_ball_restitution(run, 1.0), digits=6), ""),
        *([("restitution, relative speeds", _fmt(s.get("restitution_relative"), digits=6), "1", "")]
          if run.floor_mass is not None else []),
        ("initial energy", _fmt(s.get("energy_initial"), "J"), _fmt(_initial_energy(run), "J"), "0.068 J"),
    ]
    rows += floor_rows(run)
    rows += model_rows(run)
    if run.stress is None or run.is_3d:
        return rows
    ys = run.yield_strength
    p0 = hz.get("max_pressure")
    a_h = hz.get("max_contact_radius")
    h_tau = h_vm = h_vol = h_rate = None
    if p0 and a_h:
        h_tau, h_vm, h_vol, _ = hertz_volume_integrals(a_h, p0, run.nu, ys)
    if run.impact is not None:
        h_rate = hertz_perzyna_integral(run)
    p_max = float(np.max(run.snapshots["pressure"])) if run.snapshots is not None else None
    rows += [
        ("max contact pressure", _fmt(p_max, "GPa", 1e-9), _fmt(p0, "GPa", 1e-9), ""),
        ("max shear stress", _fmt(s.get("max_shear_stress"), "GPa", 1e-9), _fmt(h_tau, "GPa", 1e-9),
         "exceeds sigma_y (Fig. 4.5)"),
        ("  at the simulated peak F, a: 0.31 p0", "",
         _fmt(s.get("hertz_max_shear_stress_at_peak"), "GPa", 1e-9),
         ""),
        ("  its depth below the contact plane", _fmt(s.get("max_shear_stress_depth"), "mm", 1e3),
         _fmt(0.48 * a_h if a_h else None, "mm", 1e3), ""),
        ("max von Mises stress", _fmt(s.get("max_von_mises_stress"), "GPa", 1e-9),
         _fmt(h_vm, "GPa", 1e-9), ""),
        ("first yield (von Mises >= sigma_y)", _fmt(s.get("first_yield_time"), "us", US),
         _fmt(hertz_first_yield(run), "us", US), "soon after contact"),
        ("first yield (Tresca, max shear >= sigma_y/2)", _fmt(s.get("first_yield_time_tresca"), "us", US),
         "", ""),
        ("max shear >= sigma_y (thesis's Fig. 4.5 level)",
         _fmt(s.get("max_shear_exceeds_yield_strength_time"), "us", US), "", "yes"),
        ("max volume above yield (von Mises)", _fmt(s.get("yield_volume_max"), "mm^3", 1e9),
         _fmt(h_vol, "mm^3", 1e9), ""),
        ("int mu dE_p/dt dt (eq. 4.8)", _fmt(s.get("plastic_energy_rate_integral"), "J Pa s"),
         _fmt(h_rate, "J Pa s"), "-1.25e4 J Pa s"),
        ("plastic energy, mu = 1e5 .. 1e6 Pa s",
         " .. ".join(_fmt(e, "J") for e in (s.get("plastic_energy_range") or [None, None])),
         " .. ".join(_fmt(h_rate / m if h_rate else None, "J") for m in perzyna.MU_RANGE),
         "-0.125 .. -0.0125 J"),
        ("  as a fraction of the initial energy",
         " .. ".join(_fmt(e, digits=3)
                     for e in (s.get("plastic_energy_fraction_of_initial") or [None, None])),
         "", "-1.8 .. -0.18"),
        ("wave front speed", _fmt(s.get("wave_speed_measured"), "m/s"),
         f"c_L = {run.wave_speed:.0f} m/s", "5625 m/s"),
    ]
    return rows


def _initial_energy(run: RunData) -> float | None:
    """The Hertz sphere's kinetic energy at first contact: 1/2 m (V_n^2 + V_t^2) + 1/2 (2/5 m R^2) |w|^2, with
    V_t = ball.speed sin(ball.angle) and w = ball.spin (both 0 for a normal impact)."""
    if run.impact is None:
        return None
    ball = run.scene.get("ball") or {}
    v_t = float(ball.get("speed", 0.0)) * math.sin(math.radians(float(ball.get("angle") or 0.0)))
    spin = np.asarray(ball.get("spin") or [0.0, 0.0, 0.0], dtype=float)
    m = run.impact.mass
    return 0.5 * m * (run.impact.speed**2 + v_t**2) + 0.2 * m * run.radius**2 * float(spin @ spin)


def _vector(v, unit: str) -> str:
    """[x, y, z] with 4 significant digits and the unit; n/a if missing."""
    if not v:
        return "n/a"
    return "[" + ", ".join(f"{float(c):.4g}" for c in v) + f"] {unit}"


def model_rows(run: RunData) -> list[tuple[str, str, str, str]]:
    """(quantity, simulation, Hertz, thesis) rows of a 3D run (issue 17): the model, its dofs, the rigid
    motion after the impact (an elastic normal impact: straight back up at e v0, no spin) and the peak nodal
    pressure of the contact patch against Hertz's p0. [] for the axisymmetric model."""
    if not run.is_3d:
        return []
    s = run.summary
    hz = s.get("hertz") or {}
    from .friction import is_oblique, rigid_body_rebound

    v_ref = f"[0, 0, {run.speed:.4g}] m/s" if run.speed > 0 else ""
    w_ref = "[0, 0, 0] rad/s"
    ref = rigid_body_rebound(run) if is_oblique(run) else None
    if ref is not None:  # an oblique impact or spin: the rigid body's rebound with the run's e (friction.py)
        v_ref = f"[{ref['velocity_x']:.4g}, 0, {ref['velocity_z']:.4g}] m/s (rigid body)"
        w_ref = f"[0, {ref['angular_velocity_y']:.4g}, 0] rad/s (rigid body)"
    rows = [
        ("kinematics", "3d", "", "axisymmetric"),
        ("symmetry", str(s.get("symmetry") or "none"), "", ""),
        ("dofs", str(s.get("dofs")), "", ""),
        ("velocity_final", _vector(s.get("velocity_final"), "m/s"), v_ref, ""),
        ("angular_velocity_final", _vector(s.get("angular_velocity_final"), "rad/s"), w_ref, ""),
    ]
    if run.patch is not None:
        from .view3d import patch_pressure

        p, _, _ = patch_pressure(run.patch, run.patch["peak_forces"])
        rows.append(("max contact pressure (nodal F/w at the peak force)", _fmt(float(p.max()), "GPa", 1e-9),
                     _fmt(hz.get("max_pressure"), "GPa", 1e-9), ""))
    return rows


def floor_rows(run: RunData) -> list[tuple[str, str, str, str]]:
    """(quantity, simulation, Hertz, thesis) rows of a deformable floor's energy and dent (issue 13)."""
    s = run.summary
    if run.floor is None or s.get("floor_energy_final") is None:
        return []
    e0 = float(s.get("energy_initial") or 0.0)

    def frac(x):
        return f" ({x / e0:.3g} E0)" if e0 > 0 and x is not None else ""

    ef = s["floor_energy_final"]
    if run.floor_mass is None:
        expected = "0 (quasi-static)"
    else:  # the floor's share of the energy in the 1-D elastic collision of the two masses
        m, M, v = run.mass, run.floor_mass, run.speed
        expected = _fmt(0.5 * M * (2.0 * m * v / (m + M)) ** 2, "J") + " (elastic collision)"
    rows = [("floor energy left (kinetic + elastic)", _fmt(ef, "J") + frac(ef), expected, "rigid floor")]
    if s.get("floor_energy_absorbed") is not None:
        ea = s["floor_energy_absorbed"]
        rows.append(("floor energy absorbed (dashpots)", _fmt(ea, "J") + frac(ea), "", ""))
    if s.get("floor_plastic_dissipation") is not None:
        ep = s["floor_plastic_dissipation"]
        rows.append(("floor plastic work", _fmt(ep, "J") + frac(ep), "0", ""))
    if s.get("floor_permanent_dent") is not None:
        rows.append(("floor permanent dent", _fmt(s["floor_permanent_dent"], "um", US), "0", ""))
    return rows


PLASTIC_HEADER = ("quantity", "simulation", "Thornton 1997", "Hertz / Johnson (elastic)")


def _ball_restitution(run: RunData, relative: float) -> float:
    """The ball's own restitution (rebound over impact speed) for a free floor of mass M, from the relative
    one e and momentum: (e M - m) / (m + M)."""
    m, M = run.mass, run.floor_mass
    return (relative * M - m) / (m + M)


def plastic_work(run: RunData) -> float | None:
    """The run's plastic work (J) of the first impact: the ball's plus the floor's."""
    parts = [run.summary.get(k) for k in ("plastic_dissipation", "floor_plastic_dissipation")]
    parts = [float(x) for x in parts if x is not None]
    return sum(parts) if parts else None


def permanent_approach(run: RunData) -> float | None:
    """The approach left after separation (m): the ball's permanent flattening plus the floor's dent (the
    summary measures them apart), Thornton's delta_r; None if neither was measured."""
    parts = [run.summary.get(k) for k in ("permanent_dent", "floor_permanent_dent")]
    parts = [float(x) for x in parts if x is not None]
    return sum(parts) if parts else None


def plasticity_rows(run: RunData) -> list[tuple[str, str, str, str]]:
    """Rows (PLASTIC_HEADER) of a j2 run: restitution, dent, maxima and first yield against Thornton 1997
    and the elastic Hertz impact / Johnson's first yield (sec. 6.2), and the energy left. [] if elastic."""
    th = run.thornton_model()
    if th is None:
        return []
    s, hz = run.summary, run.impact
    fy, first = run.first_yield(), run.first_plastic_row()
    th_hist = th.time_history()
    e0 = float(s.get("energy_initial") or 0.0)
    wp = plastic_work(run)
    e = s.get("restitution") if run.floor_mass is None else s.get("restitution_relative")  # Thornton's: relative
    dent = permanent_approach(run)
    vib = s.get("permanent_dent_vibration")
    dent_txt = _fmt(dent, "um", US) + (f" +- {vib * US:.2g}" if dent is not None and vib is not None else "")
    if s.get("floor_permanent_dent") is not None:
        ball_dent = _fmt(s["permanent_dent"], "um", US) if s.get("permanent_dent") is not None else "elastic"
        dent_txt += (f" (ball {ball_dent}, floor "
                     f"{_fmt(s['floor_permanent_dent'], 'um', US)})")
    vibration = None
    if s.get("energy_final") is not None and s.get("rebound_speed") is not None:
        vibration = s["energy_final"] - 0.5 * s["mass"] * s["rebound_speed"] ** 2
    e_th = th.restitution
    rows = [
        ("restitution", _fmt(e, digits=4), _fmt(e_th, digits=4), "1"),
        ("permanent dent (approach left after separation)", dent_txt, _fmt(th.residual_approach, "um", US), "0"),
        ("max approach", _fmt(s.get("max_indentation"), "um", US), _fmt(th.max_approach, "um", US),
         _fmt(hz.max_indentation, "um", US)),
        ("peak contact force", _fmt(s.get("max_contact_force"), "kN", 1e-3), _fmt(th.max_force, "kN", 1e-3),
         _fmt(hz.max_contact_force, "kN", 1e-3)),
        ("max contact radius", _fmt(s.get("max_contact_radius"), "mm", 1e3), _fmt(th.max_contact_radius, "mm", 1e3),
         _fmt(hz.max_contact_radius, "mm", 1e3)),
        ("contact time", _fmt(s.get("contact_time"), "us", US), _fmt(th_hist.contact_time, "us", US),
         _fmt(hz.contact_time, "us", US)),
        ("first yield: contact force", _fmt(first["force"] if first else None, "N"), _fmt(th.yield_force, "N"),
         _fmt(fy.force, "N")),
        ("first yield: approach", _fmt(first["approach"] if first else None, "um", US),
         _fmt(th.yield_approach, "um", US), _fmt(fy.approach, "um", US)),
        ("first yield: time", _fmt(first["time"] if first else None, "us", US), "",
         _fmt(hertz_first_yield(run), "us", US)),
        ("first yield: peak pressure p0 / Y", "", f"{th.limiting_pressure / run.yielding_body()[1]:.4g}",
         f"{fy.pressure / run.yielding_body()[1]:.4g} (depth {fy.depth * 1e3:.3g} mm)"),
        ("yield velocity", "", _fmt(th.yield_velocity, "m/s"), _fmt(fy.velocity, "m/s")),
        ("plastic work", _fmt(wp, "J"), _fmt(th.kinetic_energy * (1 - e_th**2), "J"), "0"),
        ("  as a fraction of the initial energy", _fmt(wp / e0 if wp is not None and e0 > 0 else None, digits=4),
         _fmt(1 - e_th**2, digits=4), "0"),
        ("vibration left in the ball (E_final - 1/2 m v_rebound^2)", _fmt(vibration, "J"), "0", "0"),
        ("max equivalent plastic strain", _fmt(s.get("max_plastic_strain"), digits=4), "", "0"),
        ("plastic zone volume", _fmt(s.get("plastic_zone_volume"), "mm^3", 1e9), "", "0"),
    ]
    if e is not None and e0 > 0 and wp is not None and vibration is not None:
        losses = wp + vibration + float(s.get("energy_dissipated_viscous") or 0.0) \
            - float(s.get("energy_contact_work") or 0.0) + float(s.get("floor_energy_final") or 0.0) \
            + float(s.get("floor_energy_absorbed") or 0.0)
        rows.append(("(1 - e^2) E0 against plastic + vibration + viscous + contact (+ floor)",
                     f"{_fmt((1 - e**2) * e0, 'J')} against {_fmt(losses, 'J')}", "", ""))
    return rows


PERZYNA_HEADER = ("quantity", "coupled model", "thesis estimate, eq. 4.8 / mu",
                  "sigma : d eps_p/dt of the same law (2 x eq. 4.8)")


def perzyna_rows(run: RunData) -> tuple[list[tuple[str, str, str, str]], str]:
    """The run's plastic work beside the thesis's Perzyna estimate (sec. 4.3): the rate integral of eq. 4.8
    on the quasi-static Hertz field (`hertz_perzyna_integral`, J Pa s, <= 0 in the thesis's sign) over mu.

    Eq. 4.8 writes 1/(2 mu) (P_K sigma - sigma) : sigma; with Perzyna's d eps_p/dt = (sigma - P_K sigma) / mu
    (eq. 1.32, the model's law) the plastic power sigma : d eps_p/dt is twice that, so both are given. On
    the thesis ball at 160 um the coupled plastic work is 0.34, 0.88 and 1.02 times the doubled estimate
    at mu = 1e6, 1e7 and 1e8 Pa s (2 G t_c / mu = 7.4, 0.74, 0.074): the estimate holds once the flow is small.
    Returns (rows, one sentence on why the estimate and the run differ); ([], "") for an elastic ball.
    """
    if run.model != "j2" or run.impact is None:
        return [], ""
    integral = hertz_perzyna_integral(run)
    wp = run.summary.get("plastic_dissipation")
    mu = run.viscosity
    rows = [("int mu dE_p/dt dt on the Hertz field (J Pa s)", "", _fmt(integral, "J Pa s"),
             _fmt(2 * integral, "J Pa s"))]
    if mu > 0:
        est = -integral / mu
        rows.append((f"plastic work at mu = {mu:.3g} Pa s", _fmt(wp, "J"), _fmt(est, "J"), _fmt(2 * est, "J")))
        g = run.youngs / (2.0 * (1.0 + run.nu))
        ratio = (f" (here 2 G t_c / mu = {2 * g * run.impact.contact_time / mu:.3g}, and the coupled model's plastic "
                 f"work is {wp / est:.3g} times the eq. 4.8 column)" if wp else "")
    else:
        rows.append(("plastic work, rate independent (mu = 0)", _fmt(wp, "J"), "infinite (1/mu)", "infinite"))
        lo, hi = (-integral / m for m in perzyna.MU_RANGE)
        rows.append(("  the estimate at the thesis's mu = 1e5 .. 1e6 Pa s", "", f"{_fmt(lo, 'J')} .. {_fmt(hi, 'J')}",
                     f"{_fmt(2 * lo, 'J')} .. {_fmt(2 * hi, 'J')}"))
        ratio = " (here mu = 0, rate independent: the estimate is infinite)"
    p0_y = run.impact.max_pressure / run.yield_strength
    sentence = (f"They differ because the estimate integrates Perzyna's rate over the elastic Hertz stress, which "
                f"overshoots the yield surface (p0 = {p0_y:.3g} Y at maximum compression, against "
                f"{thornton.first_yield_on_axis(run.nu).pressure_ratio:.3g} Y at first yield) and is not relaxed "
                "by the flow it predicts, whereas in the coupled model the flow brings the stress back towards the "
                "surface; the estimate is therefore only meaningful when the plastic flow is small, i.e. mu large "
                f"against 2 G t_c (shear modulus G, contact time t_c){ratio}, and then the coupled plastic work "
                "tends to the right-hand column, since eq. 4.8 carries a factor 1/2 that the power "
                "sigma : d eps_p/dt of Perzyna's law does not.")
    return rows, sentence


def recovery_rows(run: RunData) -> list[tuple[str, ...]]:
    """(time, method, max shear, its depth, max von Mises, yield volume, mu dEp/dt) at the compared times."""
    if not run.recoveries:
        return []
    times = sorted({r[0] for r in run.recoveries})
    pick = {times[-1]}  # Hertz's maximum compression (the last compared time)
    pick |= {min(times, key=lambda t: abs(t - 5e-6))}
    out = []
    for t, method, tau, _r, z, vm, vol, rate in run.recoveries:
        if t in pick:
            out.append((f"{t * US:.2f} us", method, _fmt(tau, "GPa", 1e-9), _fmt(z + run.radius, "mm", 1e3),
                        _fmt(vm, "GPa", 1e-9), _fmt(vol, "mm^3", 1e9), _fmt(rate, "J Pa")))
    return out


RECOVERY_HEADER = ("time", "recovery", "max shear", "its depth", "max von Mises", "volume above yield",
                   "mu dE_p/dt")
