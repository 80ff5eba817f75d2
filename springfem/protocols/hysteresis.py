"""Hysteresis protocol (docs/model.md): step the middle node up and down, release, record.

Three corners remove the rigid motions and define the horizontal plane: corner ``c0`` is
fixed, ``c1`` slides on the line from ``c0`` towards it and ``c2`` slides in the plane
through it parallel to the plane of the three corners. Before stepping, the start state is
moved rigidly so that ``c0`` is at the origin, ``c1`` on the +x axis and ``c2`` in the plane
z = 0 (with y > 0): the corner constraints then read "c0 fixed, c1 on the x axis, c2 in
z = 0", every height is measured from the plane of the corners, and "upward" is +z.

Each step imposes the middle node's height ``Z_mid`` (displacement control), relaxes with it
held (the *held* state), then releases it and relaxes with only the corner constraints (the
*released* state), whose mean height ``Z_avg`` is recorded. The held state is the start of
the next step (``carry="held"``, the default): the protocol is a quasi-static
displacement-controlled sweep, and each release probes which minimum the sheet falls into
from there. With ``carry="released"`` the next step starts from the released state instead
(the middle node is then moved to its next imposed height from wherever it fell).
"""

from __future__ import annotations

import time

import numpy as np

from springfem.analysis.intersection import self_intersects
from springfem.energy.constraints import Constraints
from springfem.protocols.base import (
    COUNTS,
    Outcome,
    relax_options,
    run_relax,
    sum_counts,
    summary_head,
)
from springfem.protocols.checks import SceneError, integer, positive
from springfem.protocols.stepwise import StepReport, Steps, run_stepwise
from springfem.protocols.work import Work, count
from springfem.solvers.relaxation import relax

__all__ = ["hysteresis", "corner_nodes", "corner_frame", "schedule", "loop_area",
           "find_jumps", "find_plateaus"]


def corner_nodes(lattice):
    """The three corner nodes ``(c0, c1, c2)`` of a builder lattice.

    ``c0`` is node 0 (row 0, column 0), ``c1`` the last node of row 0 and ``c2`` the first
    node of the last row (index ``j * cols + i``). Lattices without ``row`` / ``col`` point
    data use the nodes extremal in x + y, x - y and y - x of the reference points.
    """
    pd = lattice.point_data
    if "row" in pd and "col" in pd:
        row, col = np.asarray(pd["row"]), np.asarray(pd["col"])
        c0 = np.flatnonzero((row == row.min()) & (col == col.min()))[0]
        c1 = np.flatnonzero((row == row.min()) & (col == col.max()))[0]
        c2 = np.flatnonzero((row == row.max()) & (col == col.min()))[0]
    else:
        x, y = lattice.points[:, 0], lattice.points[:, 1]
        c0, c1, c2 = np.argmin(x + y), np.argmax(x - y), np.argmax(y - x)
    return int(c0), int(c1), int(c2)


def corner_frame(x, corners):
    """Move ``x`` rigidly: ``c0`` to the origin, ``c1`` onto +x, ``c2`` into z = 0 (y > 0).

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Positions (units of length).
    corners : tuple of int
        ``(c0, c1, c2)``, not collinear.

    Returns
    -------
    ndarray, shape (N, 3)
        The moved positions (a proper rotation plus a translation of ``x``).
    """
    x = np.asarray(x, dtype=float)
    c0, c1, c2 = corners
    ex = x[c1] - x[c0]
    ex /= np.linalg.norm(ex)
    v = x[c2] - x[c0]
    ez = np.cross(ex, v)
    if np.linalg.norm(ez) < 1e-12 * np.linalg.norm(v):
        raise ValueError("the three corners are collinear: they do not define a plane")
    ez /= np.linalg.norm(ez)
    R = np.array([ex, np.cross(ez, ex), ez])  # rows: the new axes, right-handed
    return (x - x[c0]) @ R.T


def schedule(amplitude, step, cycles):
    """Imposed offsets of the middle node: 0 -> +A -> -A -> 0, ``cycles`` times.

    Parameters
    ----------
    amplitude, step : float
        Amplitude A and step size (same units, e.g. lattice spacings); A / step is rounded
        to an integer number n of steps.
    cycles : int
        Number of cycles.

    Returns
    -------
    ndarray, shape (4 n cycles + 1,)
        Offsets, starting at 0 (the initial state) and ending at 0.

    Examples
    --------
    >>> schedule(1.0, 0.5, 1).tolist()
    [0.0, 0.5, 1.0, 0.5, 0.0, -0.5, -1.0, -0.5, 0.0]
    """
    if not (np.isfinite(amplitude) and amplitude > 0 and np.isfinite(step) and step > 0):
        raise ValueError(f"amplitude and step must be positive, got {amplitude!r}, {step!r}")
    if int(cycles) != cycles or cycles < 1:
        raise ValueError(f"cycles must be a positive integer, got {cycles!r}")
    n = max(int(round(amplitude / step)), 1)
    k = np.arange(1, 4 * n + 1)
    up = np.where(k <= n, k, np.where(k <= 3 * n, 2 * n - k, k - 4 * n))  # triangle wave
    one = up * (amplitude / n)
    return np.concatenate([[0.0], np.tile(one, int(cycles))])


def loop_area(z_mid, z_avg):
    """Area enclosed by the closed polygon (z_mid, z_avg) (shoelace formula), >= 0.

    Parameters
    ----------
    z_mid, z_avg : array_like, shape (M,)
        Vertices of the loop; the polygon is closed from the last vertex back to the first.

    Returns
    -------
    float
        |oint Z_avg dZ_mid| (units of length^2). A figure-eight counts its lobes with
        opposite signs.

    Examples
    --------
    >>> loop_area([0, 1, 1, 0], [0, 0, 1, 1])
    1.0
    """
    x, y = np.asarray(z_mid, dtype=float), np.asarray(z_avg, dtype=float)
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)))


def find_jumps(z_avg, *, factor=3.0, tol=1e-3):
    """Steps whose change of ``z_avg`` is a jump: above ``factor`` x the median change and ``tol``.

    Parameters
    ----------
    z_avg : array_like, shape (M,)
        Recorded heights (units of length).
    factor : float
        Multiple of the median |change| between consecutive records.
    tol : float
        Absolute floor of the threshold (units of length), so that round-off in a
        loop-free run is never a jump.

    Returns
    -------
    ndarray of int
        Indices k (1 <= k < M) such that record k jumped from record k - 1.
    """
    dz = np.abs(np.diff(np.asarray(z_avg, dtype=float)))
    if len(dz) == 0:
        return np.zeros(0, dtype=np.int64)
    threshold = max(factor * float(np.median(dz)), tol)
    return np.flatnonzero(dz > threshold) + 1


def find_plateaus(z_avg, *, tol=1e-3, min_length=3):
    """Runs of consecutive records over which ``z_avg`` stays within ``tol`` of the run's first.

    Parameters
    ----------
    z_avg : array_like, shape (M,)
        Recorded heights (units of length).
    tol : float
        Largest departure from the run's first value (units of length).
    min_length : int
        Fewest records in a plateau.

    Returns
    -------
    list of (int, int)
        ``(start, stop)`` index ranges (stop exclusive) of the plateaus.
    """
    z = np.asarray(z_avg, dtype=float)
    out, start = [], 0
    for k in range(1, len(z) + 1):
        if k == len(z) or abs(z[k] - z[start]) > tol:
            if k - start >= min_length:
                out.append((start, k))
            start = k
    return out


def _middle_node(x):
    """The node nearest the centroid of ``x`` in the xy projection."""
    d = np.linalg.norm(x[:, :2] - x[:, :2].mean(axis=0), axis=1)
    return int(np.argmin(d))


_SAVED = ("x", "energy", "converged", *COUNTS)  # what a checkpoint keeps of each relaxation


class _Step(dict):
    """A relaxation of a step, read from the step's values: the fields of :data:`_SAVED`
    as attributes, its counts as items (a count an older checkpoint lacks is 0)."""

    def __init__(self, values, name):
        super().__init__({f: int(values.get(f"{name}_{f}", 0)) for f in COUNTS})
        for f in ("x", "energy", "converged", "nit"):
            setattr(self, f, values[f"{name}_{f}"])


def _step_values(held, released):
    """The values of a step (what its checkpoint keeps): both relaxations' :data:`_SAVED`."""
    return {f"{name}_{f}": getattr(r, f) for name, r in (("held", held), ("released", released))
            for f in _SAVED}


def hysteresis(model, x, *, amplitude=3.0, step=0.25, cycles=4, method="flow", mid=None,
               corners=None, hold="point", carry="held", jump_factor=3.0, jump_tol=1e-3,
               plateau_tol=1e-3, series=None, callback=None, checkpoint=None, progress=None,
               **relax_options):
    """Run the hysteresis protocol: step the middle node, release, record Z_avg.

    Parameters
    ----------
    model : springfem.Model
    x : array_like, shape (N, 3)
        Start state (units of length), e.g. the relaxed flat sheet
        (:func:`springfem.solvers.starts.relaxed_flat`). It is first moved rigidly into the
        corner frame (:func:`corner_frame`).
    amplitude : float
        Largest imposed offset of the middle node, in lattice spacings ``a``.
    step : float
        Step of the imposed offset, in lattice spacings.
    cycles : int
        Number of cycles 0 -> +amplitude -> -amplitude -> 0.
    method : str
        Minimiser (default the physical gradient flow).
    mid : int, optional
        The stepped node (default the node nearest the centroid of ``x`` in projection).
    corners : tuple of int, optional
        ``(c0, c1, c2)``: fixed, on the line towards ``c1`` and in the plane (default
        :func:`corner_nodes`).
    hold : {"point", "height"}
        ``"point"``: the middle node is held at a prescribed position (its previous x, y and
        the imposed z); ``"height"``: only its z is held (it slides freely in x, y).
    carry : {"held", "released"}
        Which state of a step is the start of the next one (see the module docstring).
    jump_factor, jump_tol : float
        A jump is a change of Z_avg between consecutive records above ``jump_factor`` times
        the median change and above ``jump_tol * a`` (:func:`find_jumps`).
    plateau_tol : float
        Plateaus: at least 3 consecutive records within ``plateau_tol * a`` of each other
        (:func:`find_plateaus`).
    series : str or Path, optional
        A ``.pvd`` path: the released states are written there, one frame per record (time =
        record index, since Z_mid repeats; :func:`springfem.io.write_series`).
    callback : callable, optional
        Passed to every relaxation (e.g. a :class:`springfem.runs.progress.Progress`).
    checkpoint : str, Path or springfem.io.checkpoint.Checkpoint, optional
        Save every step there, and continue from the saved steps of an earlier run with the
        same inputs (a run that was killed): the result is the same as one uninterrupted
        run. Default: no checkpoints.
    progress : None, bool or file-like
        A bar over the steps (4 n cycles, n = amplitude / step) with ETA, the relaxations of
        each step below it (:mod:`springfem.progress`). None (default): as the code
        around it, off unless turned on; True: on ``sys.stderr``; a stream: there.
    **relax_options
        Passed to :func:`springfem.relax` (``gtol``, ``maxiter``, ``backend``, ...).

    Returns
    -------
    dict
        ``z_mid`` (M,): imposed height of the middle node above the corner plane (units of
        length; record 0 is the start, then one record per step, M = 4 n cycles + 1 with
        n = amplitude / step); ``z_avg`` (M,): mean node height after release; ``z_held``
        (M,): mean node height in the held state; ``z_mid_released`` (M,): the middle node's
        height after release; ``energy_held``, ``energy`` (M,): energies (units of k a^2);
        ``cycle`` (M,): cycle number of each record (0 for the start); ``loop_area``:
        |oint Z_avg dZ_mid| over the last cycle (units of length^2); ``loop_areas``: the same
        for every cycle; ``jumps``: record indices that jumped, ``n_jumps``; ``plateaus``:
        (start, stop) index ranges, ``n_plateaus``; ``converged``: every relaxation
        converged; ``nit``, ``nfactor``, ``nsolve``, ``nfev``, ``njev``, ``nhev``: the
        counts of every relaxation, summed; ``self_intersecting``: some held or released
        surface passes through itself (:func:`springfem.analysis.intersection.self_intersects`);
        ``x_start`` (corner frame), ``x_held`` and
        ``x_released`` (M, N, 3); ``mid``, ``corners``, ``series`` (the path or None),
        ``time_s``.

    Notes
    -----
    Z_avg is the mean z of all nodes; in the corner frame the plane of the corners is z = 0,
    so it is the mean height above that plane. The first imposed Z_mid is the middle node's
    height in the start state; later ones add the schedule's offsets (:func:`schedule`)
    times ``a``, each step counted from the previous *imposed* value.
    """
    if hold not in ("point", "height"):
        raise ValueError(f"hold must be 'point' or 'height', got {hold!r}")
    if carry not in ("held", "released"):
        raise ValueError(f"carry must be 'held' or 'released', got {carry!r}")
    steps = _Cycles(model, x, amplitude=amplitude, step=step, cycles=cycles, mid=mid,
                    corners=corners, hold=hold, carry=carry, jump_factor=jump_factor,
                    jump_tol=jump_tol, plateau_tol=plateau_tol,
                    relax_options=dict(relax_options, method=method, callback=callback))
    return run_stepwise(steps, model, steps.x_start, steps.parameters, steps.mid, steps.corners,
                        hold, carry, method, relax_options, checkpoint=checkpoint,
                        series=series, progress=progress)


class _Cycles(Steps):
    """The steps of :func:`hysteresis`: one per imposed offset of the middle node.

    A step holds the middle node at its imposed height and relaxes (the held state), then
    releases it and relaxes again (the released state); ``carry`` says which of the two the
    next step starts from.
    """

    name = "hysteresis"

    def __init__(self, model, x, *, amplitude, step, cycles, mid, corners, hold, carry,
                 jump_factor, jump_tol, plateau_tol, relax_options):
        self.t0 = time.perf_counter()
        self.lattice = model.lattice
        self.model = model
        self.a = float(self.lattice.a)
        self.parameters = schedule(amplitude, step, cycles) * self.a
        self.cycles = int(cycles)
        self.corners = corner_nodes(self.lattice) if corners is None else tuple(
            int(c) for c in corners)
        self.x_start = corner_frame(np.asarray(x, dtype=float).reshape(-1, 3), self.corners)
        self.mid = _middle_node(self.x_start) if mid is None else int(mid)
        if self.mid in self.corners:
            raise ValueError(f"the middle node {self.mid} is one of the corners {self.corners}")
        c0, c1, c2 = self.corners
        self.base = {"fixed": [c0], "lines": {c1: [1.0, 0, 0]}, "planes": {c2: [0, 0, 1.0]}}
        self.free = Constraints(**self.base)
        self.hold, self.carry = hold, carry
        self.jump_factor, self.jump_tol, self.plateau_tol = jump_factor, jump_tol, plateau_tol
        self.relax_options = relax_options  # of every relaxation, with method and callback
        self.z_mid0 = float(self.x_start[self.mid, 2])
        self.current = self.x_start  # the start of the next step
        self.records = {k: [] for k in ("z_held", "z_avg", "z_mid_released", "energy_held",
                                        "energy")}
        self.x_held, self.x_released, self.converged = [], [], True
        self.counts = sum_counts()

    def _held_constraints(self, start):
        """The corners, and the middle node at ``start``'s position or height (``hold``)."""
        base, mid = self.base, self.mid
        if self.hold == "point":
            return Constraints(**base, prescribed={mid: start[mid]})
        return Constraints(base["fixed"], base["lines"], {**base["planes"], mid: [0, 0, 1.0]})

    def compute(self, k, offset):
        """Impose the height ``z_mid0 + offset``, relax held, release, relax again."""
        start = self.current.copy()
        start[self.mid, 2] = self.z_mid0 + offset
        held = relax(self.model, start, constraints=self._held_constraints(start),
                     **self.relax_options)
        released = relax(self.model, held.x, constraints=self.free, **self.relax_options)
        return _step_values(held, released)

    def record(self, k, values):
        """The heights and energies of the held and released states."""
        held, released = _Step(values, "held"), _Step(values, "released")
        self.converged &= bool(held.converged and released.converged)
        self.counts = sum_counts(self.counts, held, released)
        self.x_held.append(held.x)
        self.x_released.append(released.x)
        rec = self.records
        rec["z_held"].append(held.x[:, 2].mean())
        rec["z_avg"].append(released.x[:, 2].mean())
        rec["z_mid_released"].append(released.x[self.mid, 2])
        rec["energy_held"].append(held.energy)
        rec["energy"].append(released.energy)
        self.current = held.x if self.carry == "held" else released.x
        return False

    def report(self, k, values):
        """The step number, the imposed Z_mid and the released Z_avg (units of length)."""
        return StepReport(k + 1, {"Z_mid": self.z_mid0 + float(self.parameters[k]),
                                  "Z_avg": float(self.records["z_avg"][-1])})

    def frames(self):
        """The released states, one frame per record."""
        return iter(np.array(self.x_released)), {}

    def summary(self, series, failed):
        """The records as arrays, the loop areas per cycle, the jumps and the plateaus."""
        out = {k: np.array(v, dtype=float) for k, v in self.records.items()}
        offsets, cycles, a = self.parameters, self.cycles, self.a
        z_mid = self.z_mid0 + offsets
        n = (len(offsets) - 1) // cycles
        areas = [loop_area(z_mid[c * n:(c + 1) * n + 1], out["z_avg"][c * n:(c + 1) * n + 1])
                 for c in range(cycles)]
        jumps = find_jumps(out["z_avg"], factor=self.jump_factor, tol=self.jump_tol * a)
        plateaus = find_plateaus(out["z_avg"], tol=self.plateau_tol * a)
        x_held, x_released = self.x_held, np.array(self.x_released)
        out.update(
            z_mid=z_mid, cycle=np.r_[0, np.repeat(np.arange(1, cycles + 1), n)],
            loop_area=areas[-1], loop_areas=np.array(areas), jumps=jumps,
            n_jumps=int(len(jumps)), plateaus=plateaus, n_plateaus=len(plateaus),
            converged=bool(self.converged), **self.counts,
            self_intersecting=any(self_intersects(xs, self.lattice.triangles)
                                  for xs in (*x_held, *x_released)),
            x_start=self.x_start, x_held=np.array(x_held), x_released=x_released, mid=self.mid,
            corners=self.corners, series=series, time_s=time.perf_counter() - self.t0,
        )
        return out


# --------------------------------------------------------------------------------------
# the scene's [protocol] type = "hysteresis"
# --------------------------------------------------------------------------------------

NAME = "hysteresis"
KEYS = {"amplitude": 3.0, "step": 0.25, "cycles": 4}
METHOD = "flow"  # which minimum is found matters: the flow unless [solver] method says
SERIES = True


def resolve(t):
    """``amplitude`` and ``step`` of the imposed height, the number of ``cycles``."""
    return {"amplitude": positive("[protocol] amplitude", t.get("amplitude", KEYS["amplitude"])),
            "step": positive("[protocol] step", t.get("step", KEYS["step"])),
            "cycles": integer("[protocol] cycles", t.get("cycles", KEYS["cycles"]), 1)}


def check(scene, n_nodes):
    """The protocol sets its own constraints."""
    if any(scene["constraints"].values()):
        raise SceneError("[constraints]", f"protocol {NAME!r} sets its own constraints")


def work(p, n_nodes):
    """4 n cycles + 1 records (n = amplitude / step, :func:`schedule`), two relaxations
    each; the held and the released state of every record are kept, and copied once."""
    ratio = p["amplitude"] / p["step"]
    n = max(round(ratio), 1) if ratio < 2**53 else ratio
    steps = 4 * n * p["cycles"] + 1
    return Work(steps=steps, states=4 * steps, keys="[protocol] amplitude, step, cycles",
                how=f"4 x cycles x amplitude / step = {count(steps)} imposed heights (two "
                    "relaxations each)",
                fewer="use a larger step, a smaller amplitude or fewer cycles")


def run(scene, callback=None, out_dir=None, checkpoint=None):
    """Relax, then cycle the imposed height: ``z_mid``, ``z_avg``, ``loop_area``,
    ``loop_areas``, ``n_jumps``, ``n_plateaus``, ``self_intersecting`` (``nit``, ``nfev``
    and the other counts: every relaxation, resumed ones too, the edge-spring reference's
    included). Every relaxation takes the scene's ``[solver]`` table."""
    out, lat, model, x = run_relax(scene, callback)
    p, pvd = scene["protocol"], scene["output"]["pvd"]
    r = hysteresis(model, x, amplitude=p["amplitude"], step=p["step"], cycles=p["cycles"],
                   checkpoint=checkpoint, **relax_options(scene, callback))
    out.update(z_mid=r["z_mid"].tolist(), z_avg=r["z_avg"].tolist(),
               loop_area=float(r["loop_area"]), loop_areas=np.asarray(r["loop_areas"]).tolist(),
               n_jumps=int(r["n_jumps"]), n_plateaus=int(r["n_plateaus"]),
               self_intersecting=bool(r["self_intersecting"]),
               converged=bool(out["converged"] and r["converged"]),
               **sum_counts(out, r))
    series = None
    if pvd is not None:
        # the imposed height Z_mid goes up and down again: the PVD time is the record index,
        # each frame names its Z_mid and Z_avg in field data
        frames = [{"x": xk, "field_data": {"z_mid": float(zm), "z_avg": float(za)}}
                  for zm, za, xk in zip(r["z_mid"], r["z_avg"], r["x_released"])]
        series = {"path": out_dir / pvd, "frames": frames}
    return Outcome(out, lat, model, r["x_released"][-1], series=series)


def summary(scene, result):
    """The shared lines, then the loop."""
    return [*summary_head(scene, result),
            f"loop      area {result['loop_area']:.4g} a^2 (last cycle), "
            f"{result['n_jumps']} jumps, {result['n_plateaus']} plateaus over "
            f"{len(result['z_mid'])} steps"]
