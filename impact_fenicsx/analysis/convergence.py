"""Convergence of a ladder of runs: Richardson extrapolation of the finest levels, the observed order between
neighbouring levels and a least-squares order (pure Python; used by the error-against-run-time study,
studies/accuracy.py).

Reference: L. F. Richardson, Phil. Trans. R. Soc. A 210 (1911) 307; P. J. Roache, Verification and Validation
in Computational Science and Engineering (1998), ch. 5.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = ["fitted_order", "pairwise_orders", "richardson"]


def richardson(levels: Sequence[float], values: Sequence[float | None], order: float) -> dict:
    """The limit level -> 0 of a ladder by Richardson extrapolation of its three finest levels.

    With q1, q2, q3 at levels l, r l, r^2 l the observed order is p = log((q3 - q2) / (q2 - q1)) / log r and
    the limit q1 + (q1 - q2) / (r^p - 1). The theoretical `order` is used instead when the differences
    change sign or p falls outside [0.5, 4] (then the ladder is not in its asymptotic range: flagged), and
    with only two levels. Equal finest values (a quantity read off the node spacing) are their own limit.

    Returns dict(reference, observed_order, order_used, uncertainty = |reference - q1|, levels, note).
    """
    pts = sorted((lv, q) for lv, q in zip(levels, values, strict=True) if q is not None and math.isfinite(q))
    out = {
        "reference": None,
        "observed_order": None,
        "order_used": None,
        "uncertainty": None,
        "levels": [lv for lv, _ in pts[:3]],
        "note": "",
    }
    if len(pts) < 2:
        out["note"] = "fewer than two levels"
        return out
    (l1, q1), (l2, q2) = pts[0], pts[1]
    r = l2 / l1
    p = order
    if q1 == q2:
        out.update(reference=q1, uncertainty=0.0, note="finest two equal")
        return out
    if len(pts) >= 3:
        l3, q3 = pts[2]
        d1, d2 = q2 - q1, q3 - q2
        if abs(l3 / l2 - r) > 1e-6 * r:
            out["note"] = "levels not in a constant ratio; theoretical order"
        elif d1 * d2 > 0:
            p_obs = math.log(d2 / d1) / math.log(r)
            out["observed_order"] = p_obs
            if 0.5 <= p_obs <= 4.0:
                p = p_obs
            else:
                out["note"] = f"observed order {p_obs:.2f} outside [0.5, 4]; theoretical order {order:g}"
        else:
            out["note"] = f"differences change sign; theoretical order {order:g}"
    else:
        out["note"] = f"two levels; theoretical order {order:g}"
    ref = q1 + (q1 - q2) / (r**p - 1.0)
    out.update(reference=ref, order_used=p, uncertainty=abs(ref - q1))
    return out


def pairwise_orders(levels: Sequence[float], errors: Sequence[float | None]) -> list[float | None]:
    """log(e_{i+1} / e_i) / log(l_{i+1} / l_i) between neighbouring levels (finest first)."""
    pts = sorted(zip(levels, errors, strict=True))
    out = []
    for (la, ea), (lb, eb) in zip(pts, pts[1:], strict=False):
        ok = ea is not None and eb is not None and ea != 0 and eb != 0
        out.append(math.log(abs(eb / ea)) / math.log(lb / la) if ok else None)
    return out


def fitted_order(levels: Sequence[float], errors: Sequence[float | None]) -> float | None:
    """Least-squares slope of log|error| against log(level) over a ladder without its finest level (whose
    error is mostly the extrapolation's); None with fewer than three usable levels."""
    pts = sorted((lv, abs(e)) for lv, e in zip(levels, errors, strict=True) if e)[1:]
    if len(pts) < 3:
        return None
    xs = [math.log(lv) for lv, _ in pts]
    ys = [math.log(e) for _, e in pts]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx if sxx else None
