# %% [markdown]
# # impact_fenicsx from Python: a run, its history against Hertz, a sweep, a plastic ball
#
# A script in percent format: `python3 examples/tutorial.py [OUT]` runs it top to bottom (inside
# `scripts/in-env`, also under `mpirun -n 2`), and Jupyter (with jupytext) or VS Code open it as a notebook,
# one cell per `# %%`. The results go into `OUT`, else `$IMPACT_TUTORIAL_OUT`, else `runs/tutorial/`. It takes
# a few seconds: every run here is on the coarse 160 um mesh. tests/test_tutorial.py runs it, so what it
# shows stays true.

# %%
import os
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files, no window: also on a machine without a display
import matplotlib.pyplot as plt
import numpy as np
from mpi4py import MPI


def find_repo(start: Path) -> Path:
    """The checkout holding scenes/ (the script's own, or the notebook's working folder or one above it)."""
    for folder in (start, *start.parents):
        if (folder / "scenes" / "coarse.toml").exists():
            return folder
    raise FileNotFoundError(f"no scenes/coarse.toml in {start} or above it")


REPO = find_repo(Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd())
sys.path.insert(0, str(REPO))  # the package from this checkout
import impact_fenicsx  # noqa: E402
from impact_fenicsx.analysis.thornton import ThorntonImpact  # noqa: E402

RANK0 = MPI.COMM_WORLD.rank == 0  # under mpirun every rank runs the cells; one prints and draws
in_notebook = "ipykernel" in sys.modules
if __name__ == "__main__" and len(sys.argv) > 1 and not in_notebook:
    OUT = Path(sys.argv[1])
else:
    OUT = Path(os.environ.get("IMPACT_TUTORIAL_OUT", REPO / "runs" / "tutorial"))


def say(*args) -> None:
    if RANK0:
        print(*args, flush=True)


say(f"results in {OUT}")

# %% [markdown]
# ## One run
#
# `simulate` takes a scene file (or a dict with the TOML's sections, or a `Scene`), keyword overrides of any
# scene key (`ball__speed=3.0`, or `**{"ball.speed": 3.0}`) and a run folder (`out=None`: a new temporary
# folder, kept). `force=True` lets this cell run again into the same folder. `scenes/coarse.toml` is the thesis
# ball (R = 1 cm steel, 2 m/s) on the rigid floor with 160 um elements at the contact. The finite element
# contact is about 2 % shorter and 2 % stiffer than Hertz's quasi-static one at every mesh (the ball's waves;
# -1.95 % and +2.38 % in the mesh limit, docs/study.md); the contact radius moves in steps of the node spacing.

# %%
run = impact_fenicsx.simulate(REPO / "scenes" / "coarse.toml", out=OUT / "coarse", force=True)
s, hertz = run.summary, run.summary["hertz"]  # summary.json as a dict; Hertz's values under "hertz"
for key, label, unit, scale in (("contact_time", "contact time", "us", 1e6),
                                ("max_contact_force", "peak force", "N", 1.0),
                                ("max_contact_radius", "contact radius", "mm", 1e3)):
    say(f"{label}: {s[key] * scale:.4f} {unit} (Hertz {hertz[key] * scale:.4f} {unit}, "
        f"{(s[key] / hertz[key] - 1) * 100:+.2f} %)")
say(f"restitution: {s['restitution']:.6f}")
say(f"energy: final / initial - 1 = {s['energy_final'] / s['energy_initial'] - 1:+.2e}")

# %% [markdown]
# ## The contact force against Hertz
#
# `run.history` holds history.csv as arrays, one per column (`time` in s, `contact_force` in N, the energies in
# J, ...). The scene gives the quasi-static Hertz impact (analysis/hertz.py): F(t) from
# m delta'' = -4/3 E* sqrt(R) delta^(3/2) (Johnson, Contact Mechanics, sec. 11.4).

# %%
h = run.history
theory = run.scene.hertz_impact()
t = np.linspace(0.0, 1.1 * theory.contact_time, 400)
figure = OUT / "force_vs_hertz.png"
if RANK0:
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(t * 1e6, theory.force_time_history(t) / 1e3, "k--", label="Hertz (quasi-static)")
    ax.plot(h["time"] * 1e6, h["contact_force"] / 1e3, label="finite elements, 160 um")
    ax.set_xlabel("time (us)")
    ax.set_ylabel("contact force (kN)")
    ax.set_title("R = 1 cm steel ball at 2 m/s on a rigid floor")
    ax.legend()
    fig.tight_layout()
    fig.savefig(figure, dpi=120)
    plt.close(fig)
say(f"history: {len(h['time'])} rows, columns {', '.join(list(h)[:6])}, ...")
say(f"figure: {figure}")

# %% [markdown]
# ## A sweep over the impact speed
#
# `sweep` runs the scene for every value (every combination when several keys vary), spread over the MPI ranks,
# and returns the table (`rows`, one dict per case; `column(name)` as an array). Hertz's contact time goes as
# v^(-1/5); the fitted exponent of the finite element contact times is printed beside it.

# %%
table = impact_fenicsx.sweep(REPO / "scenes" / "coarse.toml", {"ball.speed": [1.0, 2.0, 3.0]},
                             out=OUT / "sweep", force=True)
for row in table.rows:
    hertz_time = run.scene.hertz_impact(row["ball.speed"]).contact_time
    say(f"speed {row['ball.speed']:.1f} m/s: contact time {row['contact_time'] * 1e6:.4f} us "
        f"(Hertz {hertz_time * 1e6:.4f} us), restitution {row['restitution']:.6f}")
exponent = np.polyfit(np.log(table.column("ball.speed")), np.log(table.column("contact_time")), 1)[0]
say(f"contact time exponent: {exponent:.4f} (Hertz -0.2)")
say(f"sweep table: {table.out / 'sweep.csv'}")

# %% [markdown]
# ## A plastic ball
#
# `scenes/plastic.toml` is the same ball, elastic-perfectly plastic (von Mises, Y = 2 GPa): at 2 m/s it is ten
# times past its first-yield speed, so it keeps a dent and bounces back slower. On the scene's own 40 um mesh
# the run takes about 13 s; the coarse mesh here takes a few (restitution 0.837 against 0.823 at the mesh limit,
# docs/plasticity.md). Thornton's (1997) quasi-static model is printed beside it: the finite element ball
# rebounds better and keeps about half his dent, because his model caps the contact pressure at 1.6 Y while the
# computed one keeps rising (docs/plasticity.md, "Against Thornton").

# %%
plastic = impact_fenicsx.simulate(REPO / "scenes" / "plastic.toml", out=OUT / "plastic", force=True,
                                  mesh__size_contact=160e-6)
p, b = plastic.summary, plastic.scene.ball
thornton = ThorntonImpact.from_ball(b.radius, b.density, b.youngs_modulus, b.poisson_ratio,
                                    plastic.scene.impact_speed, b.yield_strength)
say(f"j2 restitution: {p['restitution']:.5f} (Thornton 1997: {thornton.restitution:.5f})")
say(f"j2 dent: {p['permanent_dent'] * 1e6:.3f} um (Thornton 1997: {thornton.residual_approach * 1e6:.3f} um)")
say(f"j2 plastic work: {p['plastic_dissipation']:.5f} J of {p['energy_initial']:.5f} J")

# %% [markdown]
# ## Next
#
# * Every run folder holds `summary.json`, `history.csv` and `scene.toml` (the resolved scene);
#   `python3 run.py report OUT/coarse` draws its figures and report.md.
# * The same runs from the command line: `python3 run.py scenes/coarse.toml --out runs/coarse` and
#   `python3 run.py sweep scenes/coarse.toml --vary ball.speed=1,2,3`.
