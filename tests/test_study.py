"""The error-against-run-time study (benchmarks/study.py): Richardson extrapolation, and a cheap dt ladder."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from mpi4py import MPI

from benchmarks.study import Case, fitted_order, pairwise_orders, richardson, run_cases

# ------------------------------------------------------------------------------------ Richardson (exact data)


@pytest.mark.parametrize("p", [1.0, 2.0, 1.5])
def test_richardson_recovers_order_and_limit(p):
    levels = [0.01, 0.02, 0.04, 0.08]
    values = [3.0 + 0.7 * h**p for h in levels]
    r = richardson(levels, values, order=2.0)
    # exact data: order and limit to rounding (1e-9 is log/division round-off on these magnitudes)
    assert r["observed_order"] == pytest.approx(p, abs=1e-9)
    assert r["reference"] == pytest.approx(3.0, abs=1e-12)
    errors = [v / 3.0 - 1 for v in values]
    assert all(o == pytest.approx(p, abs=1e-9) for o in pairwise_orders(levels, errors))
    assert fitted_order(levels, errors) == pytest.approx(p, abs=1e-9)


def test_richardson_falls_back_to_the_theoretical_order():
    # differences change sign: not in the asymptotic range, so the theoretical order is used and flagged
    r = richardson([1.0, 2.0, 4.0], [1.0, 1.1, 1.05], order=2.0)
    assert r["observed_order"] is None and r["order_used"] == 2.0 and "change sign" in r["note"]
    assert r["reference"] == pytest.approx(1.0 - 0.1 / 3.0)
    # equal finest values (a quantity read off the node spacing) are their own limit
    assert richardson([1.0, 2.0, 4.0], [5.0, 5.0, 6.0], 1.0)["reference"] == 5.0


# ------------------------------------------------------------------------------------ a cheap dt ladder

CFL = (0.5, 1.0, 2.0, 4.0)  # dt / (h / c_L) on the 160 um mesh: 3516 ... 441 steps, about 3 s in all


@pytest.fixture(scope="module")
def ladder(tmp_path_factory):
    comm = MPI.COMM_WORLD
    out = comm.bcast(str(tmp_path_factory.mktemp("study")) if comm.rank == 0 else None, root=0)
    cases = [
        Case("time", scheme, "lu", "tron", 160e-6, c)
        for scheme in ("redistributed", "redistributed_newmark")
        for c in CFL
    ]
    rows = run_cases(cases, Path(out), comm, warm_up=False)
    assert all(r["status"] == "ok" for r in rows), [r["status"] for r in rows]
    return {
        scheme: sorted((r for r in rows if r["scheme"] == scheme), key=lambda r: r["dt"])
        for scheme in ("redistributed", "redistributed_newmark")
    }


def test_halving_dt_halves_the_contact_time_error(ladder):
    """The redistributed scheme is first order in the contact time.

    The contact impulse h lambda^{k+1} acts at the end of the step (backward Euler in the contact force),
    and the release is located to within one step (the extrapolation of the last force interval is capped
    at one step): the error is O(dt), so halving dt halves it. Band: the node-by-node release makes the
    per-ladder order scatter by about +-0.5 around 1 (docs/study.md, 160 um: 0.9 to 1.5 between levels);
    second order would be 2.
    """
    rows = ladder["redistributed"]
    dts = [r["dt"] for r in rows]
    t_c = [r["contact_time"] for r in rows]
    rich = richardson(dts[:3], t_c[:3], order=2.0)
    errors = [t / rich["reference"] - 1.0 for t in t_c]
    orders = pairwise_orders(dts, errors)
    print(
        f"\nredistributed, 160 um: contact time {[f'{t * 1e6:.4f}' for t in t_c]} us at cfl {CFL}; "
        f"Richardson order {rich['observed_order']}, pairwise orders of the error {orders}"
    )
    assert rich["observed_order"] is not None and 0.5 <= rich["observed_order"] <= 1.7
    # the coarsest step's error against the reference is 2^p times the next one's, p in the same band
    assert 2**0.5 <= errors[3] / errors[2] <= 2**1.7
    assert errors[3] > 0  # the capped extrapolation releases late, never early


def test_both_redistributed_schemes_converge_to_one_limit(ladder):
    """The two massless-node schemes share the spatial discretisation, so their dt -> 0 limits agree.

    Tolerance: the spread of the two limits is the extrapolation's uncertainty, measured 5e-5 of the contact
    time and 3e-5 of the peak force on this mesh with a finer ladder (docs/study.md); 5e-4 is a tenth of the
    0.5 % target.
    """
    refs = {}
    for scheme, rows in ladder.items():
        dts = [r["dt"] for r in rows][:3]
        refs[scheme] = {
            key: richardson(dts, [r[key] for r in rows][:3], order=2.0)["reference"]
            for key in ("contact_time", "max_contact_force")
        }
    for key in ("contact_time", "max_contact_force"):
        a, b = refs["redistributed"][key], refs["redistributed_newmark"][key]
        print(f"{key}: dt -> 0 limits {a:.8g} (redistributed), {b:.8g} (newmark)")
        assert math.isclose(a, b, rel_tol=5e-4)
