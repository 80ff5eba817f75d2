"""RODAS4 and RODAS3: L-stable Rosenbrock methods of order 4 and 3 for the flow.

For the overdamped flow du/dt = f(u) = -g(u), with Jacobian -H, a step of size h from u
solves six linear systems with the one matrix ``G = H + I/(gamma h)``:

    G k_i = f(u + sum_{j<i} a_ij k_j) + sum_{j<i} (c_ij / h) k_j,   i = 1..6,

and takes ``u + sum_i m_i k_i``. The method is stiffly accurate (the last two stages are the
solution), so the local error of the order-3 embedded solution is ``k_6`` itself. Hairer and
Wanner, *Solving Ordinary Differential Equations II* (2nd ed., 1996), section IV.7, give the
coefficients; they are used here in the form of Hairer's ``rodas.f`` (and of the KPP
Rosenbrock integrators), in which ``a`` and ``c`` are transformed so that one factorisation
of ``G`` serves all six stages and no matrix-vector product with the Jacobian is needed.

One step costs one factorisation (or one lagged-factor PCG set-up), six solves and five new
gradients, plus the gradient and Hessian of the state taken, which the next step needs.
Being a Rosenbrock (not a W-) method, its order rests on the exact Jacobian: the Hessian is
evaluated at every accepted state. :data:`RODAS3` (four stages, order 3, embedded order 2)
has the same form; its second stage is taken at the step's own state, so a step costs four
solves and two new gradients.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from springfem.solvers.linalg import NotPositiveDefinite

__all__ = ["Rosenbrock", "Tableau", "RODAS4", "RODAS3", "TABLEAUS", "prepare"]

#: Diagonal coefficient: the step matrix is H + I / (GAMMA h).
GAMMA = 0.25

#: Stage weights a_ij (j < i), rows 2..6 (``rodas.f``, METHOD = 1).
A = (
    (1.544,),
    (0.9466785280815826, 0.2557011698983284),
    (3.314825187068521, 2.896124015972201, 0.9986419139977817),
    (1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895),
    (1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1.0),
)

#: Coupling coefficients c_ij (j < i), rows 2..6, each divided by h in the stage equations.
C = (
    (-5.6688,),
    (-2.430093356833875, -0.2063599157091915),
    (-0.1073529058151375, -9.594562251023355, -20.47028614809616),
    (7.496443313967647, -10.24680431464352, -33.99990352819905, 11.7089089320616),
    (8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136,
     -6.058818238834054),
)

#: Solution weights m_i: the solution is stage 6's state plus k_6.
M = (1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1.0, 1.0)

class Tableau(NamedTuple):
    """A Rosenbrock method in the transformed form above.

    ``a`` and ``c`` are the rows 2..s of the strictly lower triangular coefficients, ``m``
    the solution weights, ``e`` the weights of the error estimate (solution minus embedded
    solution), ``order`` the exponent of the step-size rule (the order of the local error
    estimate, ``min(p, p_hat) + 1``).
    """

    name: str
    gamma: float
    a: tuple
    c: tuple
    m: tuple
    e: tuple
    order: int


RODAS4 = Tableau("rodas4", GAMMA, A, C, M, (0.0,) * 5 + (1.0,), 4)

#: RODAS3: four stages, order 3 with an embedded order-2 solution, L-stable and stiffly
#: accurate (Sandu, Verwer, Blom, Spee, Carmichael & Potra, *Atmos. Environ.* 31 (1997)
#: 3459-3472; coefficients as in the KPP Rosenbrock integrators). Stage 2 is taken at the
#: step's own state, so a step needs two new gradients where RODAS4 needs five.
RODAS3 = Tableau("rodas3", 0.5,
                 ((0.0,), (2.0, 0.0), (2.0, 0.0, 1.0)),
                 ((4.0,), (1.0, -1.0), (1.0, -1.0, -8.0 / 3.0)),
                 (2.0, 0.0, 1.0, 1.0), (0.0, 0.0, 0.0, 1.0), 3)
TABLEAUS = {t.name: t for t in (RODAS4, RODAS3)}


class Rosenbrock:
    """Rosenbrock steps of the flow du/dt = -g(u) with an embedded local-error estimate.

    Parameters
    ----------
    solver : object
        A factor (``factor(H, shift)``, ``solve(b)``; raises NotPositiveDefinite) or a
        :class:`springfem.solvers.lagged.ShiftedPCG` (``prepare(H, shift)``, ``solve(b)``).
    atol : float
        Local error allowed per step (units of length, max-norm).
    rtol : float
        Relative part of the allowed error, times the step's max-norm.
    tableau : Tableau
        The method, :data:`RODAS4` by default.

    Notes
    -----
    Step-size control as in Hairer's ``rodas.f``: the next step is ``h * fac`` with
    ``fac = clip(0.9 (allowed / err)^(1/q), 1/5, 6)``, ``q`` the tableau's ``order``,
    bounded by the predictive controller after accepted steps and not grown right after a
    rejection.
    """

    #: Step-size factor bounds and safety factor (``rodas.f``: FAC1 = 5, FAC2 = 1/6, 0.9).
    grow_max, shrink_max, safety = 6.0, 0.2, 0.9

    def __init__(self, solver, atol, rtol=0.0, tableau=RODAS4):
        self.solver, self.atol, self.rtol, self.tableau = solver, atol, rtol, tableau
        self._fresh = new_states(tableau)
        self._rejected = False
        self._previous = None  # (dt, scaled error) of the last accepted step

    def propose(self, problem, u, g, H, dt):
        """``(du, err, allowed)`` of a step of ``dt`` from ``u``, or None where the step
        matrix ``H + I/(gamma dt)`` is not positive definite or a stage state has no finite
        gradient.

        Parameters
        ----------
        problem : object with ``evaluate(u, 1)``
        u, g : ndarray, shape (n,)
            The state and its gradient.
        H : sparse matrix, shape (n, n)
            The Hessian at ``u``: a Rosenbrock method's order rests on the exact Jacobian.
        dt : float
        """
        t = self.tableau
        try:
            prepare(self.solver, H, 1.0 / (t.gamma * dt))
            k = [self.solver.solve(-g)]
            gi = g
            for a_i, c_i, fresh in zip(t.a, t.c, self._fresh):
                if fresh:
                    gi = problem.evaluate(u + sum(a * kj for a, kj in zip(a_i, k) if a), 1)[1]
                    if not np.all(np.isfinite(gi)):
                        return None
                rhs = -gi + sum((c / dt) * kj for c, kj in zip(c_i, k))
                k.append(self.solver.solve(rhs))
        except NotPositiveDefinite:
            return None
        du = sum(m * kj for m, kj in zip(t.m, k))
        est = sum(e * kj for e, kj in zip(t.e, k) if e)
        err = float(np.max(np.abs(est), initial=0.0))
        allowed = self.rtol * float(np.max(np.abs(du), initial=0.0)) + self.atol
        return du, err, allowed

    def next_dt(self, dt, err, allowed):
        """The next step size after a step of ``dt`` with error ``err`` against ``allowed``.

        After an accepted step that follows another, Gustafsson's predictive controller
        (``rodas.f``, ``PRED``) also bounds it by ``h (h_prev / h) (e_prev / e^2)^(1/q)``
        in units of the allowed error, which anticipates a growing error and spares
        rejections.
        """
        q = 1.0 / self.tableau.order
        e = err / allowed
        lo, hi = 1.0 / self.grow_max, 1.0 / self.shrink_max
        shrink = lo if e == 0.0 else max(lo, min(hi, e ** q / self.safety))
        if e <= 1.0:
            if self._previous is not None:
                h_prev, e_prev = self._previous
                gus = (h_prev / dt) * (e * e / e_prev) ** q / self.safety
                shrink = max(shrink, max(lo, min(hi, gus)))
            self._previous = (dt, max(1e-2, e))
            if self._rejected:
                shrink = max(shrink, 1.0)
        self._rejected = e > 1.0
        return dt / shrink


def new_states(tableau):
    """Per stage 2..s, whether its state differs from the previous stage's (stage 1's is the
    step's own): only a new state needs a new gradient, an unchanged one keeps the last."""
    s = len(tableau.m)
    states = [(0.0,) * s] + [tuple(a) + (0.0,) * (s - len(a)) for a in tableau.a]
    return tuple(b != a for a, b in zip(states, states[1:]))


def prepare(solver, H, shift):
    """Factorise ``H + shift I`` (a factor) or set up its PCG (a ShiftedPCG)."""
    if hasattr(solver, "prepare"):
        solver.prepare(H, shift)
    else:
        solver.factor(H, shift)
