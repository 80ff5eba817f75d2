"""Springback: squeeze a shaped cylinder inwards, release, and see whether it returns.

See docs/model.md. The shaped sheet's cylinder axis is found by a least-squares circle fit
of its (y, z) positions (the axis is along x, as the shaping protocol builds it). For each
strength ``s`` of a radial potential ``1/2 s r^2`` towards that axis, the sheet is squeezed
from the shaped state and relaxed, then released (potential removed) and relaxed again.
Per step: the deformation reached (relative decrease of the mean distance to the axis), the
largest strain of any spring in the squeezed state, the residual strain after release (rms
relative change of spring lengths from the shaped state: the strain between start and end),
its largest spring, whether the sheet returned (residual strain below ``return_tol``) and
whether the squeezed or the released surface passes through itself
(:func:`springfem.analysis.intersection.self_intersects`). Each squeeze starts from the shaped
state, so the steps are independent trials of growing strength.

By default the sheet cannot pass through itself: a contact repulsion between non-bonded
nodes (:mod:`springfem.energy.contact`) acts during the squeeze and the release. Its default range
is 0.9 a and stiffness 10 k: at 0.5 a the squeezed 1.9 pi puckered 7 x 7 cylinder still
passes through itself (a node slips through a triangle, whose centroid is a / sqrt 3 = 0.58 a
from its corners), and at 1 k the strongest default squeeze (0.1 k) pushes it through.
The squeezed and the released state of every step can be written as a PVD series
(``series=``).
"""

from __future__ import annotations

import numpy as np

from springfem.analysis import geometry
from springfem.analysis.intersection import self_intersects
from springfem.energy import potentials
from springfem.energy.contact import Contact
from springfem.lattices import spring_lengths
from springfem.protocols import shape
from springfem.protocols.base import (
    COUNTS,
    Outcome,
    relax_options,
    relax_summary,
    sum_counts,
    summary_head,
)
from springfem.protocols.checks import SceneError, boolean, is_real, number, positive, show
from springfem.protocols.stepwise import StepReport, Steps, run_stepwise
from springfem.protocols.work import Work
from springfem.solvers.relaxation import relax

__all__ = ["fit_axis", "springback", "CONTACT_RANGE", "CONTACT_STIFFNESS"]

#: Default contact range (units of a) and stiffness (units of k); see the module docstring.
CONTACT_RANGE, CONTACT_STIFFNESS = 0.9, 10.0


def fit_axis(x):
    """Axis (along x) of a cylinder-like sheet: circle fit of the (y, z) positions.

    Returns
    -------
    point : ndarray, shape (3,)
        A point of the axis, ``(0, y_c, z_c)``.
    radius : float
        Radius of the fitted circle (units of length).
    """
    y, z = x[:, 1], x[:, 2]
    # Algebraic (Kasa) fit: y^2 + z^2 = 2 a y + 2 b z + c.
    A = np.column_stack([2 * y, 2 * z, np.ones_like(y)])
    (a, b, c), *_ = np.linalg.lstsq(A, y * y + z * z, rcond=None)
    return np.array([0.0, a, b]), float(np.sqrt(c + a * a + b * b))


def _mean_radius(x, point):
    return float(np.mean(np.linalg.norm(x[:, 1:] - point[1:], axis=1)))


_STEP_FIELDS = ("strength", "deformation", "max_strain", "residual_strain",
                "max_residual_strain", "returned", "self_intersecting_squeezed",
                "self_intersecting_released", "converged")


def _strains(springs, x, L0):
    """Relative length change of every spring from ``L0``, shape (n_springs,)."""
    return (spring_lengths(springs, x) - L0) / L0


def springback(model, x_shaped, *, strengths=None, return_tol=1e-3, method="flow",
               contact=True, contact_range=CONTACT_RANGE, contact_stiffness=CONTACT_STIFFNESS,
               series=None, callback=None, checkpoint=None, progress=None, **relax_options):
    """Squeeze-and-release steps of growing strength on a shaped sheet.

    Parameters
    ----------
    model : springfem.Model
        The sheet's energy (without the squeeze).
    x_shaped : ndarray, shape (N, 3)
        The relaxed shaped sheet (cylinder axis along x).
    strengths : array_like, optional
        Strengths of the radial potential (units of k), increasing. Default: 12 values
        geometrically spaced from 1e-4 to 1e-1.
    return_tol : float
        The sheet has returned when the rms relative spring-length change after release is
        below this.
    method : str
        Minimiser (default the gradient flow: which minimum is found matters here).
    contact : bool
        Add the contact repulsion between non-bonded nodes (default True), so the sheet
        cannot pass through itself.
    contact_range, contact_stiffness : float
        Its range ``r_c`` (units of a, default 0.9) and stiffness ``k_c`` (units of k,
        default 10); see :class:`springfem.energy.contact.Contact`.
    series : str or Path, optional
        A ``.pvd`` path: the squeezed and then the released state of every step are written
        there, 2 frames per step (frame ``2 k`` squeezed, ``2 k + 1`` released; time = frame
        index), with point data ``displacement`` from the shaped state
        (:func:`springfem.io.write_series`).
    callback, checkpoint : optional
        As for :func:`springfem.protocols.hysteresis.hysteresis`: passed to every
        relaxation, and the per-step checkpoints that let a killed run continue.
    progress : None, bool or file-like
        A bar over the strengths (one squeeze and release each) with ETA, the relaxations of
        each step below it (:mod:`springfem.progress`). None (default): as the code
        around it, off unless turned on; True: on ``sys.stderr``; a stream: there.
    **relax_options
        Passed to :func:`springfem.relax`.

    Returns
    -------
    dict
        ``steps`` (list of dicts: ``strength``, ``deformation`` (relative decrease of the
        mean radius), ``max_strain`` (largest relative length change of any spring, squeezed
        against shaped), ``residual_strain`` (rms relative spring-length change, released
        against shaped), ``max_residual_strain`` (its largest spring), ``returned``,
        ``self_intersecting_squeezed``, ``self_intersecting_released``, ``converged``,
        and the counts of its two relaxations, ``nit``, ``nfactor``, ``nsolve``, ``nfev``,
        ``njev``, ``nhev``),
        ``self_intersecting`` (any step's surface passed through itself), ``contact``
        (None, or the range and stiffness used), ``max_recovered`` (largest deformation
        after which the sheet returned, before the first irreversible step; 0 if none),
        ``ipr`` (IPR of the dihedral change at the first irreversible step, None if every
        step returned),
        ``moved_most`` (nodes that moved most there, after rigid alignment), ``radius`` (of
        the shaped cylinder), ``x_released`` (the first irreversible end state or None),
        ``states`` (the squeezed and released positions of every step, in turn) and
        ``series`` (the PVD path or None).
    """
    strengths = np.geomspace(1e-4, 1e-1, 12) if strengths is None else np.asarray(strengths)
    if strengths.ndim != 1 or np.any(strengths <= 0) or np.any(np.diff(strengths) <= 0):
        raise ValueError("strengths must be positive and increasing")
    used, touch = None, model.contact  # contact=False keeps the model's own (usually none)
    if contact:
        touch = Contact(model.lattice, range=contact_range, stiffness=contact_stiffness)
        used = {"range": float(contact_range), "stiffness": float(contact_stiffness)}
    opts = dict(relax_options, method=method)
    if callback is not None:  # else keep a callback given among the relax options
        opts["callback"] = callback
    steps = _Squeezes(model, x_shaped, strengths, return_tol, touch, used, opts)
    return run_stepwise(steps, model, x_shaped, return_tol, method, relax_options, str(used),
                        checkpoint=checkpoint, series=series, progress=progress)


class _Squeezes(Steps):
    """The steps of :func:`springback`: one squeeze and release per strength.

    Every squeeze starts from the shaped state, so the steps are independent: nothing is
    carried from one to the next.
    """

    name = "springback"

    def __init__(self, model, x_shaped, strengths, return_tol, touch, contact, relax_options):
        self.model, self.lattice, self.x_shaped = model, model.lattice, x_shaped
        self.parameters = strengths
        self.return_tol = return_tol
        self.touch = touch  # the contact term of the squeeze and the release
        self.contact = contact  # its range and stiffness, or None
        self.relax_options = relax_options
        self.point, self.radius = fit_axis(x_shaped)
        self.L0 = spring_lengths(self.lattice.springs, x_shaped)
        self.r0 = _mean_radius(x_shaped, self.point)
        self.steps, self.states, self.max_recovered, self.first = [], [], 0.0, None

    def restore(self, saved, strength):
        """The saved step, if it is of this strength and has every field, else None.

        A checkpoint from before the squeezed state (or a field) was kept cannot fill the
        series: such a step is redone.
        """
        if saved["strength"] != strength or not all(
                f in saved for f in (*_STEP_FIELDS, "x_squeezed")):
            return None
        step = {f: saved[f].item() for f in (*_STEP_FIELDS, *COUNTS) if f in saved}
        return {"x_squeezed": saved["x_squeezed"], "x_released": saved["x_released"], **step}

    def compute(self, k, strength):
        """Squeeze towards the axis with ``strength``, relax, release, relax again."""
        lat, point, L0 = self.lattice, self.point, self.L0
        squeeze = potentials.radial(np.arange(lat.n_nodes), float(strength), point=point)
        # fresh models: each relaxation's contact pattern grows from empty, so a step does
        # not depend on the steps before it (nor on a resumed checkpoint)
        squeezed = relax(self.model.with_terms([squeeze]).with_contact(self.touch),
                         self.x_shaped, **self.relax_options)
        released = relax(self.model.with_contact(self.touch), squeezed.x, **self.relax_options)
        squeezed_x, released_x = squeezed.x, released.x
        residual = _strains(lat.springs, released_x, L0)
        strain = float(np.sqrt(np.mean(residual**2)))
        step = {"strength": float(strength),
                "deformation": 1.0 - _mean_radius(squeezed.x, point) / self.r0,
                "max_strain": float(np.max(np.abs(_strains(lat.springs, squeezed_x, L0)))),
                "residual_strain": strain,
                "max_residual_strain": float(np.max(np.abs(residual))),
                "returned": strain < self.return_tol,
                "self_intersecting_squeezed": self_intersects(squeezed_x, lat.triangles),
                "self_intersecting_released": self_intersects(released_x, lat.triangles),
                "converged": bool(squeezed.converged and released.converged),
                **sum_counts(squeezed, released)}
        return {"x_squeezed": squeezed_x, "x_released": released_x, **step}

    def record(self, k, values):
        """The step's numbers and both states; the first state the sheet did not return from."""
        step = {f: v for f, v in values.items() if f not in ("x_squeezed", "x_released")}
        self.steps.append(step)
        self.states += [values["x_squeezed"], values["x_released"]]
        if step["returned"] and self.first is None:
            self.max_recovered = max(self.max_recovered, step["deformation"])
        elif self.first is None:
            self.first = values["x_released"]
        return False

    def report(self, k, values):
        """The step number, its strength and the residual strain after release."""
        step = self.steps[-1]
        return StepReport(k + 1, {"strength": float(step["strength"]),
                                  "residual": float(step["residual_strain"])})

    def frames(self):
        """The squeezed and the released state of every step, in turn."""
        return iter(self.states), {"reference": self.x_shaped}

    def summary(self, series, failed):
        """What was recovered, and where the first irreversible change happened."""
        steps, first, x_shaped = self.steps, self.first, self.x_shaped
        crossed = any(st["self_intersecting_squeezed"] or st["self_intersecting_released"]
                      for st in steps)
        out = {"steps": steps, "max_recovered": self.max_recovered, "radius": self.radius,
               "ipr": None, "self_intersecting": bool(crossed), "contact": self.contact,
               "moved_most": [], "x_released": first, "series": series, "states": self.states}
        if first is not None:
            hinges = self.lattice.hinges()
            if len(hinges):
                out["ipr"] = geometry.dihedral_change_ipr(x_shaped, first, hinges)[0]
            moved = np.linalg.norm(geometry.align(first, x_shaped) - x_shaped, axis=1)
            out["moved_most"] = np.argsort(moved)[::-1][:5].tolist()
        return out


# --------------------------------------------------------------------------------------
# the scene's [protocol] type = "springback"
# --------------------------------------------------------------------------------------

NAME = "springback"
KEYS = {"angle": 1.9 * np.pi, "strengths": [1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1],
        "return_tol": 1e-3, "contact": True, "contact_range": CONTACT_RANGE}
METHOD = "flow"  # which minimum is found matters: the flow unless [solver] method says
SERIES = True
VIEW = "x"


def resolve(t):
    """``angle`` of the cylinder, ``strengths``, ``return_tol``, ``contact``, ``contact_range``."""
    where = "[protocol]"
    out = {"angle": number(f"{where} angle", t.get("angle", KEYS["angle"]),
                           lambda x: 0 < x <= 2 * np.pi, "an angle in (0, 2 pi] (radians)")}
    strengths = t.get("strengths", KEYS["strengths"])
    if (not isinstance(strengths, list | tuple) or not strengths
            or not all(is_real(v) and np.isfinite(v) and v > 0 for v in strengths)
            or any(b <= a for a, b in zip(strengths, strengths[1:]))):
        raise SceneError(f"{where} strengths", "expected a non-empty increasing list of "
                                               f"positive numbers, got {show(strengths)}")
    out["strengths"] = [float(v) for v in strengths]
    out["return_tol"] = positive(f"{where} return_tol", t.get("return_tol", KEYS["return_tol"]))
    out["contact"] = boolean(f"{where} contact", t.get("contact", KEYS["contact"]))
    out["contact_range"] = positive(f"{where} contact_range",
                                    t.get("contact_range", KEYS["contact_range"]))
    return out


def check(scene, n_nodes):
    """As the shape protocol: a builder lattice, no constraints, no loads."""
    shape.check(scene, n_nodes)


def work(p, n_nodes):
    """One squeeze and one release per strength, both states kept; the shaping before."""
    n = len(p["strengths"])
    return Work(steps=n, states=2 * n + 4, keys="[protocol] strengths",
                how=f"{n} strengths (two relaxations each)", fewer="give fewer strengths")


def run(scene, callback=None, out_dir=None, checkpoint=None):
    """Shape onto the cylinder, then squeeze and release: ``eta``, ``R``, ``max_recovered``,
    ``ipr``, ``steps``, ``moved_most``, ``self_intersecting``, ``contact`` (``nit``,
    ``nfev`` and the other counts: every relaxation, the flat one with its edge-spring
    reference and the shaped one, then two per squeeze step)."""
    p, pvd = scene["protocol"], scene["output"]["pvd"]
    opts = relax_options(scene, callback)
    r = shape.shaped(scene, opts)
    sb = springback(r["model"], r["x"], strengths=p["strengths"], return_tol=p["return_tol"],
                    contact=p["contact"], contact_range=p["contact_range"],
                    checkpoint=checkpoint, **opts)
    out = relax_summary(r["shaped"])
    out.update(eta=float(r["eta"]), R=float(r["R"]), max_recovered=float(sb["max_recovered"]),
               **sum_counts(r["counts"], *sb["steps"]),
               ipr=None if sb["ipr"] is None else float(sb["ipr"]), steps=sb["steps"],
               moved_most=[int(i) for i in sb["moved_most"]],
               self_intersecting=bool(sb["self_intersecting"]), contact=sb["contact"],
               converged=bool(r["converged"] and all(st["converged"] for st in sb["steps"])))
    series = None
    if pvd is not None:
        # squeezed and released states alternate: the strength repeats, so the PVD time is
        # the state's index and each frame names its strength and state in field data
        frames = [{"x": xk, "field_data": {"strength": st["strength"], "released": state}}
                  for st, pair in zip(sb["steps"], zip(sb["states"][::2], sb["states"][1::2]))
                  for state, xk in zip((False, True), pair)]
        series = {"path": out_dir / pvd, "frames": frames, "reference": r["x"]}
    x = r["x"] if sb["x_released"] is None else sb["x_released"]
    return Outcome(out, r["lattice"], r["model"], x, series=series)


def summary(scene, result):
    """The shared lines, then eta, the squeezes and what was recovered."""
    steps = ", ".join(f"{st['deformation']:.3f}{'' if st['returned'] else ' (kept)'}"
                      for st in result["steps"])
    return [*summary_head(scene, result), f"eta       {result['eta']:.6g}; squeezed by {steps}",
            f"recovered up to deformation {result['max_recovered']:.4g}; IPR of the "
            f"first irreversible change {result['ipr']}"]
