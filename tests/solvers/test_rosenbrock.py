"""RODAS4 steps against closed forms and a tight integration: order, error estimate,
stiff damping, and what it does where the step matrix is indefinite."""

import numpy as np
import pytest
import scipy.linalg as la
import scipy.sparse as sp
from scipy.integrate import solve_ivp

from springfem.solvers.linalg import ScipyFactor
from springfem.solvers.rosenbrock import RODAS3, RODAS4, A, C, M, Rosenbrock


class Quartic:
    """E = u.A.u / 2 + c sum u^4 / 4: a stand-in for a Problem (``evaluate``)."""

    def __init__(self, A, c):
        self.A, self.c = A, c

    def evaluate(self, u, order=2):
        g = self.A @ u + self.c * u**3
        H = sp.csr_matrix(self.A + np.diag(3.0 * self.c * u**2)) if order >= 2 else None
        return 0.5 * u @ self.A @ u + 0.25 * self.c * np.sum(u**4), g, H


def spd(eigenvalues, seed=0):
    Q = la.qr(np.random.default_rng(seed).normal(size=(len(eigenvalues),) * 2))[0]
    return Q @ np.diag(eigenvalues) @ Q.T


def one_step(problem, u0, h, tableau=RODAS4):
    _, g, H = problem.evaluate(u0)
    du, err, _ = Rosenbrock(ScipyFactor(), 1.0, tableau=tableau).propose(problem, u0, g, H, h)
    return u0 + du, err


def orders(errors):
    """Observed orders log2(e(h) / e(h/2)) of a sequence at halving steps."""
    e = np.asarray(errors)
    return np.log2(e[:-1] / e[1:])


H_STEPS = [0.01, 0.005, 0.0025, 0.00125]


def test_tableau_is_stiffly_accurate():
    # the last stage's state is the solution without k_6, and stage 5's is it without k_5
    assert A[4] == M[:4] + (1.0,) and A[3] == M[:4]
    assert len(C) == 5 and all(len(row) == i + 1 for i, row in enumerate(C))


def linear_errors(tableau):
    """Local errors of one step against the matrix exponential, and their estimates."""
    Amat = spd([0.3, 1.0, 2.0, 5.0, 10.0, 50.0])
    problem = Quartic(Amat, 0.0)
    u0 = np.random.default_rng(1).normal(size=6)
    errs, ests = [], []
    for h in H_STEPS:
        u1, est = one_step(problem, u0, h, tableau)
        errs.append(np.max(np.abs(u1 - la.expm(-h * Amat) @ u0)))
        ests.append(est)
    return errs, ests


def nonlinear_errors(tableau):
    """Local errors of one step on a quartic energy against a tight Radau integration."""
    problem = Quartic(spd([0.3, 1.0, 2.0, 5.0, 10.0, 50.0], seed=2), 1.0)
    u0 = np.random.default_rng(3).normal(size=6)
    errs = []
    for h in H_STEPS:
        exact = solve_ivp(lambda t, u: -problem.evaluate(u, 1)[1], (0.0, h), u0,
                          method="Radau", rtol=1e-13, atol=1e-15).y[:, -1]
        errs.append(np.max(np.abs(one_step(problem, u0, h, tableau)[0] - exact)))
    return errs


def test_linear_flow_local_error_is_fifth_order_against_the_matrix_exponential():
    errs, ests = linear_errors(RODAS4)
    assert np.all(orders(errs)[-2:] > 4.6)  # local error ~ h^5 (order 4)
    assert np.all(np.abs(orders(ests)[-2:] - 4.0) < 0.4)  # embedded order 3: ~ h^4
    assert np.all(np.array(ests) > np.array(errs))  # the estimate bounds the true error


def test_nonlinear_flow_local_error_is_fifth_order_against_a_tight_integration():
    errs = nonlinear_errors(RODAS4)
    assert np.all(orders(errs)[-2:] > 4.5)


def test_stiff_components_are_damped_in_one_step():
    # L-stability: R(z) -> 0 as z -> infinity, so a mode of stiffness 1e9 decays in one step
    # of h = 1 whatever its amplitude, while a soft mode (1e-3) follows exp(-h lambda).
    lam = np.array([1e-3, 1e9])
    problem = Quartic(np.diag(lam), 0.0)
    u1, _ = one_step(problem, np.ones(2), 1.0)
    assert abs(u1[1]) < 1e-6
    assert u1[0] == pytest.approx(np.exp(-1e-3), rel=1e-10)


def test_indefinite_step_matrix_is_refused():
    # H + I / (gamma h) has eigenvalue -2 + 4 / h < 0 for h > 2: no step is proposed
    problem = Quartic(np.diag([-2.0, 1.0]), 0.0)
    u0 = np.array([0.1, 0.1])
    _, g, H = problem.evaluate(u0)
    stepper = Rosenbrock(ScipyFactor(), 1.0)
    assert stepper.propose(problem, u0, g, H, 4.0) is None
    assert stepper.propose(problem, u0, g, H, 1.0) is not None


def test_step_size_follows_the_fourth_root_of_the_error_ratio():
    stepper = Rosenbrock(None, 1.0)
    assert stepper.next_dt(1.0, 1.0 / 16, 1.0) == pytest.approx(0.9 * 2.0)
    assert stepper.next_dt(1.0, 1e-12, 1.0) == stepper.grow_max
    assert stepper.next_dt(1.0, 1e12, 1.0) == stepper.shrink_max  # rejected
    assert stepper.next_dt(1.0, 1e-12, 1.0) == 1.0  # not grown right after a rejection


class Counting(Quartic):
    """A Quartic that counts its gradient evaluations."""

    calls = 0

    def evaluate(self, u, order=2):
        self.calls += 1
        return super().evaluate(u, order)


def test_rodas3_is_stiffly_accurate_and_reuses_the_state_of_stage_two():
    # stage 4's state is the solution without k_4; stage 2 is taken at the step's own state
    assert RODAS3.a[2] == RODAS3.m[:3] and RODAS3.m[3] == 1.0 and not any(RODAS3.a[0])
    assert RODAS3.e == (0.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize("tableau,new_gradients", [(RODAS4, 5), (RODAS3, 2)])
def test_a_step_evaluates_one_gradient_per_new_stage_state(tableau, new_gradients):
    problem = Counting(spd([1.0, 2.0, 3.0]), 1.0)
    u0 = np.array([0.3, -0.2, 0.1])
    _, g, H = problem.evaluate(u0)
    problem.calls = 0
    Rosenbrock(ScipyFactor(), 1.0, tableau=tableau).propose(problem, u0, g, H, 0.1)
    assert problem.calls == new_gradients


def test_rodas3_local_error_is_fourth_order_against_the_matrix_exponential():
    errs, ests = linear_errors(RODAS3)
    # approaching h^4 (order 3) and h^3 (embedded order 2) from below as h lambda -> 0
    assert abs(orders(errs)[-1] - 4.0) < 0.2 and np.all(np.diff(orders(errs)) > 0)
    assert abs(orders(ests)[-1] - 3.0) < 0.25 and np.all(np.diff(orders(ests)) > 0)
    assert np.all(np.array(ests) > np.array(errs))


def test_rodas3_nonlinear_local_error_is_fourth_order_against_a_tight_integration():
    errs = nonlinear_errors(RODAS3)
    assert abs(orders(errs)[-1] - 4.0) < 0.2 and np.all(np.diff(orders(errs)) > 0)


def test_rodas3_damps_stiff_components_in_one_step():
    u1, _ = one_step(Quartic(np.diag([1e-3, 1e9]), 0.0), np.ones(2), 1.0, RODAS3)
    assert abs(u1[1]) < 1e-6
    assert u1[0] == pytest.approx(np.exp(-1e-3), rel=1e-8)
