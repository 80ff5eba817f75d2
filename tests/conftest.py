"""Fixtures shared by the test files."""

import dataclasses

import pytest

from springfem.solvers.methods import METHODS, problem_force_unit
from springfem.solvers.result import sum_counts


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
    force unit), whichever module called ``relax``; ``result`` is the run's result and
    ``counts`` its counts as it returned them (a caller may add others to the result).
    """
    calls = MethodCalls()
    for name, m in list(METHODS.items()):
        def run(problem, u0, *, _real=m.run, _name=name, **kw):
            gtol = kw["gtol_abs"] / problem_force_unit(problem)
            entry = {"method": _name, "gtol": gtol, **kw}
            calls.append(entry)
            if calls.before is not None:
                calls.before(entry)
            entry["result"] = _real(problem, u0, **kw)
            entry["counts"] = sum_counts(entry["result"])
            return entry["result"]

        monkeypatch.setitem(METHODS, name, dataclasses.replace(m, run=run))
    return calls
