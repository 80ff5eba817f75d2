"""The driver of the stepwise protocols: resume, then restore or compute, save and record.

Hysteresis, springback and continuation (:mod:`~springfem.protocols.hysteresis`,
:mod:`~springfem.protocols.springback`, :mod:`~springfem.protocols.continuation`) share one
skeleton, which :func:`run_stepwise` runs:

1. open the checkpoint and take the steps saved for the same inputs
   (:func:`springfem.io.checkpoint.resume`);
2. for every step parameter in turn: take the saved step if it is usable, else compute the
   step and save it; record it (and carry the state on to the next step); tell the callback,
   if one is given; stop early if the protocol or the callback says so, or a step failed;
3. write the PVD series, if a path is given (:func:`springfem.io.write_series`);
4. summarise the run into the protocol's result.

A protocol supplies only its steps: a subclass of :class:`Steps` whose hooks say what the
step parameters are, what one step does, what is kept of it and how the run is summarised.
What a step saves is a dict of arrays and scalars (one ``step-<k>.npz`` of the checkpoint),
and a saved step comes back as such a dict: the protocol reads a computed step and a
restored one the same way, so that a resumed run is the same as an uninterrupted one.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from springfem import io
from springfem.io.checkpoint import resume
from springfem.progress import stage

__all__ = ["Steps", "StepReport", "run_stepwise"]


class StepReport(SimpleNamespace):
    """What a stepwise protocol tells its callback after a step.

    Parameters
    ----------
    nit : int
        Steps done so far (the step's index plus one).
    quantities : dict, optional
        Name -> number: what a progress line shows of the step (e.g. ``{"load": 0.3}``),
        in this order.
    **attributes
        Further values of the step, as attributes (documented by each protocol).

    Notes
    -----
    ``energy`` and ``grad_norm`` are NaN, so that a callback written for the relaxations
    (which reads a :class:`springfem.solvers.result.RelaxResult`) reads a step too.
    """

    def __init__(self, nit, quantities=None, **attributes):
        super().__init__(nit=int(nit), quantities=dict(quantities or {}), energy=np.nan,
                         grad_norm=np.nan, **attributes)


class Steps:
    """The steps of a stepwise protocol: the hooks :func:`run_stepwise` calls.

    A protocol subclasses it, sets :attr:`parameters` and fills in :meth:`compute`,
    :meth:`record`, :meth:`frames` and :meth:`summary`; :meth:`restore` and :meth:`report`
    have defaults. The state a step hands on to the next one (the start of the next
    relaxation, the point of a path) lives on the object: :meth:`record` updates it, for
    computed and restored steps alike.

    Attributes
    ----------
    parameters : sequence
        The parameter of every step, in order (an imposed offset, a strength, a step
        number): step ``k`` gets ``parameters[k]``.
    name : str
        What the progress bar of the steps is called (the protocol's name).
    """

    parameters = ()
    #: The progress stage's name (:mod:`springfem.progress`).
    name = "steps"

    def restore(self, saved, parameter):
        """The values of a step read back from the checkpoint, or None to compute it again.

        Parameters
        ----------
        saved : dict
            The step's checkpoint entry (arrays; 0-d ones as numpy scalars).
        parameter
            The step's parameter in this run.

        Returns
        -------
        dict or None
            Default: ``saved`` as it is.
        """
        return saved

    def compute(self, k, parameter):
        """Run step ``k``: the values to save and record (dict), or None if it failed."""
        raise NotImplementedError

    def record(self, k, values):
        """Keep step ``k`` and carry its state on; True ends the run after this step."""
        raise NotImplementedError

    def report(self, k, values):
        """What the callback of :func:`run_stepwise` is given after step ``k``."""
        return StepReport(k + 1)

    def frames(self):
        """The PVD series: ``(frames, options)`` for :func:`write_series`."""
        raise NotImplementedError

    def summary(self, series, failed):
        """The protocol's result, from what :meth:`record` kept.

        Parameters
        ----------
        series : Path or None
            The PVD series written, or None.
        failed : bool
            A step failed (:meth:`compute` returned None): the run ended before it.
        """
        raise NotImplementedError


def run_stepwise(steps, model, start, *inputs, checkpoint=None, series=None, callback=None,
                 progress=None):
    """Run a stepwise protocol: resume, every step, the series, the summary.

    Parameters
    ----------
    steps : Steps
        The protocol's steps.
    model : springfem.Model
    start : ndarray
        The protocol's start state (with ``model`` and ``inputs``, what tells a checkpoint's
        inputs apart: :func:`springfem.io.checkpoint.resume`).
    *inputs
        Everything else the steps depend on.
    checkpoint : None, path-like or springfem.io.checkpoint.Checkpoint
        Where every step is saved, and the saved steps of an earlier run with the same
        inputs taken from.
    series : str or Path, optional
        A ``.pvd`` path for the frames of :meth:`Steps.frames`.
    callback : callable, optional
        Called after every step (resumed ones too) with :meth:`Steps.report`; returning True
        ends the run there. Protocols whose callback goes to their relaxations leave it out.
    progress : None, bool or file-like
        A bar named :attr:`Steps.name` over the ``len(steps.parameters)`` steps, with
        ETA, each step's ``quantities`` beside it (:mod:`springfem.progress`; None: as the
        code around it, off by default). The relaxations inside a step show below it.

    Returns
    -------
    The result of :meth:`Steps.summary`.
    """
    checkpoint, saved = resume(checkpoint, model, start, *inputs)
    with stage(steps.name, total=len(steps.parameters), progress=progress,
               unit="step") as bar:
        failed = _run_steps(steps, checkpoint, saved, callback, bar)
    written = None
    if series is not None:
        frames, options = steps.frames()
        written = io.write_series(series, model.lattice, frames, **options)
    return steps.summary(written, failed)


def _run_steps(steps, checkpoint, saved, callback, bar):
    """Every step in turn, restored or computed (and saved); True if one failed.

    A saved step that :meth:`Steps.restore` refuses is computed again, and so is every step
    after it: the steps saved after it may depend on it.
    """
    for k, parameter in enumerate(steps.parameters):
        values = steps.restore(saved[k], parameter) if k < len(saved) else None
        if values is None:
            values = steps.compute(k, parameter)
            if values is None:
                return True
            saved = saved[:k]
            if checkpoint is not None:
                checkpoint.save(k, **values)
        done = steps.record(k, values)
        report = steps.report(k, values)
        bar.update(1, **report.quantities)
        if callback is not None and callback(report) is True:
            done = True
        if done:
            break
    return False

