"""Fixtures shared by the test files."""

import dataclasses

import pytest

from springfem.energy.model import force_unit
from springfem.solvers.methods import METHODS


def _unit(problem):
    unit = getattr(problem, "force_unit", None)
    return force_unit(problem.model) if unit is None else unit


class MethodCalls(list):
    """What each minimiser run received, one dict per run, with ``result`` once it ended.

    ``before``, when set, is called with the entry before the run: raising there
    interrupts the caller at that run (e.g. to test a resume).
    """

    before = None


@pytest.fixture
def method_calls(monkeypatch):
    """Every minimiser run, recorded where :func:`springfem.relax` looks it up.

    Each entry holds what the method's ``run`` received: ``method``, ``gtol_abs``,
    ``maxiter``, ``backend``, its options, and ``gtol`` (``gtol_abs`` over the problem's
    force unit), whichever module called ``relax``; ``result`` is the run's result.
    """
    calls = MethodCalls()
    for name, m in list(METHODS.items()):
        def run(problem, u0, *, _real=m.run, _name=name, **kw):
            entry = {"method": _name, "gtol": kw["gtol_abs"] / _unit(problem), **kw}
            calls.append(entry)
            if calls.before is not None:
                calls.before(entry)
            entry["result"] = _real(problem, u0, **kw)
            return entry["result"]

        monkeypatch.setitem(METHODS, name, dataclasses.replace(m, run=run))
    return calls
