"""Fixtures shared by the test files."""

import dataclasses

import pytest

from springfem.energy.model import force_unit
from springfem.solvers.methods import METHODS


def _unit(problem):
    unit = getattr(problem, "force_unit", None)
    return force_unit(problem.model) if unit is None else unit


@pytest.fixture
def method_calls(monkeypatch):
    """Every minimiser run, recorded where :func:`springfem.relax` looks it up.

    Each entry holds what the method's ``run`` received: ``method``, ``gtol_abs``,
    ``maxiter``, ``backend``, its options, and ``gtol`` (``gtol_abs`` over the problem's
    force unit), whichever module called ``relax``.
    """
    calls = []
    for name, m in list(METHODS.items()):
        def run(problem, u0, *, _real=m.run, _name=name, **kw):
            calls.append({"method": _name, "gtol": kw["gtol_abs"] / _unit(problem), **kw})
            return _real(problem, u0, **kw)

        monkeypatch.setitem(METHODS, name, dataclasses.replace(m, run=run))
    return calls
