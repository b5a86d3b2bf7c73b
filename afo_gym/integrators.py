"""The fixed-step integrators of the simulator, each a pair of Butcher tableaux.

Every method is written as an additive (IMEX) Runge–Kutta scheme for

    ż = F_E(t, z) + F_I(z),   F_I = the observer's output injection −L κ(ẽ1)   (eq. 10)

with an explicit tableau (A_E, b_E) for everything else (the plant, θᵀψ(η̂), the chain shift
and the PI law) and a diagonally implicit one (A_I, b_I) for the corrective term, sharing the
nodes c.  A stage then costs one scalar equation e + h a_ii L₁ κ(e) = r per subsystem
(:func:`afo_gym.observer.kappa_solve`).

* ``euler``, ``rk4``: explicit (A_I = A_E, b_I = b_E): the corrective term is an ordinary
  explicit term, orders 1 and 4.  Stable only below ~2/(n k κ'(0)) (:meth:`ObserverConfig.
  stable_step`); the non-smooth terms chatter at any step.
* ``imex``: ARS(4,4,3) of Ascher, Ruuth & Spiteri (Appl. Numer. Math. 25, 1997, §2.8): four
  implicit stages (SDIRK, γ = ½) after one explicit stage, order 3 for both parts and for
  their coupling, L-stable and stiffly accurate (x̂ₙ₊₁ is the last stage value, so it satisfies
  the implicit relation: a sign term lands on ẽ1 = 0 instead of chattering around it).  Its
  node 2/3 lies between the dt/2 grid of the road tables; the road is interpolated linearly
  there.  Tests check the order conditions and the convergence rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Method", "METHODS"]


@dataclass(frozen=True, eq=False)
class Method:
    """An (IMEX) Runge–Kutta method: explicit and implicit tableaux, their weights, its order."""

    name: str
    order: int
    a_explicit: np.ndarray
    b_explicit: np.ndarray
    a_implicit: np.ndarray
    b_implicit: np.ndarray

    @property
    def stages(self) -> int:
        return self.b_explicit.size

    @property
    def nodes(self) -> np.ndarray:
        return self.a_explicit.sum(axis=1)

    @property
    def implicit(self) -> bool:
        """Whether the corrective term is treated implicitly (a non-zero diagonal)."""
        return bool(np.any(np.diag(self.a_implicit) != 0.0))

    def tableau(self) -> np.ndarray:
        """The packed form the compiled core reads: (2, stages + 1, stages), rows A then b,
        [0] explicit, [1] implicit."""
        s = self.stages
        out = np.zeros((2, s + 1, s))
        out[0, :s], out[0, s] = self.a_explicit, self.b_explicit
        out[1, :s], out[1, s] = self.a_implicit, self.b_implicit
        return out


def _explicit(name: str, order: int, a: list, b: list) -> Method:
    a, b = np.array(a, dtype=float), np.array(b, dtype=float)
    return Method(name, order, a, b, a, b)


_ARS443_E = [[0, 0, 0, 0, 0], [1 / 2, 0, 0, 0, 0], [11 / 18, 1 / 18, 0, 0, 0],
             [5 / 6, -5 / 6, 1 / 2, 0, 0], [1 / 4, 7 / 4, 3 / 4, -7 / 4, 0]]
_ARS443_I = [[0, 0, 0, 0, 0], [0, 1 / 2, 0, 0, 0], [0, 1 / 6, 1 / 2, 0, 0],
             [0, -1 / 2, 1 / 2, 1 / 2, 0], [0, 3 / 2, -3 / 2, 1 / 2, 1 / 2]]

#: The methods by name (the ``method`` argument of the simulator, the envs and simulate_*).
METHODS: dict[str, Method] = {
    "euler": _explicit("euler", 1, [[0.0]], [1.0]),
    "rk4": _explicit("rk4", 4, [[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]],
                     [1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    "imex": Method("imex", 3, np.array(_ARS443_E), np.array(_ARS443_E[-1]),
                   np.array(_ARS443_I), np.array(_ARS443_I[-1])),
}
