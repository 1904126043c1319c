"""The energy ledger: named terms that the components of a run contribute, and the balance they must close.

    initial = sum of the state terms (kinetic, stored elastic, body-force potential, per body)
              + sum of the dissipated terms (viscous, plastic, absorbed at a boundary)
              - the works done on the bodies (contact work; the energy given when the ball is sent back)

(thesis eqs. 4.4-4.5 and 2.32). State terms are functions evaluated when a row is recorded; dissipated terms
and the contact work are accumulated step by step by whoever produces them (the time scheme, the material,
the absorbing boundary, the step solver). The residual of the balance, relative to the initial energy, is
checked at every history row: round-off for a direct linear solve, the solver tolerance otherwise.
"""

from __future__ import annotations

from collections.abc import Callable


class EnergyLedger:
    """The energy terms of a run (J).

    Args:
        state_terms: {name: function returning the term now (J)}: kinetic, stored elastic and body-force
            potential of every body, all summed, in this order, into the mechanical energy.
        dissipated: the names of the accumulated dissipation terms, in the order they are summed.
        works: the names of the accumulated works done on the bodies (subtracted in the balance).
    """

    def __init__(self, state_terms: dict[str, Callable[[], float]], dissipated: tuple[str, ...] = ("viscous",),
                 works: tuple[str, ...] = ("contact_work",)):
        self.state_terms = dict(state_terms)
        self.works = works
        self.accumulated: dict[str, float] = {name: 0.0 for name in (*dissipated, *works)}
        self.initial = 0.0
        self.scale = 1.0

    def start(self, scale_floor: float) -> float:
        """Set the initial energy from the state terms now; energies are judged relative to it, or to
        `scale_floor` (J) when it is zero (a ball at rest). Returns the initial energy."""
        e0 = self.mechanical()
        self.initial = e0 if e0 > 0 else 0.0
        self.scale = self.initial if self.initial > 0 else scale_floor
        return self.initial

    def add(self, name: str, value: float) -> None:
        """Accumulate `value` (J) into the term `name`."""
        self.accumulated[name] += value

    def values(self) -> dict[str, float]:
        """The state terms now."""
        return {name: fn() for name, fn in self.state_terms.items()}

    def mechanical(self, values: dict[str, float] | None = None) -> float:
        """Sum of the state terms (kinetic + elastic + potential of every body), J."""
        values = self.values() if values is None else values
        total = 0.0
        first = True
        for v in values.values():
            total = v if first else total + v
            first = False
        return total

    def dissipated(self) -> float:
        """Sum of the dissipated terms (the works excluded), J."""
        total = 0.0
        for name, v in self.accumulated.items():
            if name not in self.works:
                total += v
        return total

    def work(self) -> float:
        """Sum of the works done on the bodies (contact work, the energy given at a relaunch), J."""
        total = 0.0
        for name in self.works:
            total += self.accumulated[name]
        return total

    def residual(self, mechanical: float) -> float:
        """(mechanical + dissipated - works - initial) / scale: zero when the balance closes."""
        return (mechanical + self.dissipated() - self.work() - self.initial) / self.scale

    def state(self) -> dict:
        """What a checkpoint saves."""
        return {"accumulated": dict(self.accumulated), "initial": self.initial, "scale": self.scale}

    def restore(self, state: dict) -> None:
        self.accumulated.update(state["accumulated"])
        self.initial, self.scale = state["initial"], state["scale"]
