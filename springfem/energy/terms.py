"""The bar and hinge terms of a sheet, and the hinge defaults: one builder for every model.

:class:`springfem.Model` (a finite sheet) and :class:`springfem.analysis.periodic.PeriodicProblem`
(a periodic cell, over its node images) both build their springs and hinges with
:func:`sheet_terms`, so the hinge defaults below hold for both.

Examples
--------
>>> import numpy as np
>>> terms, hinge = sheet_terms(np.array([[0, 1]]), 1.0, 1.0, bending="paper",
...                            hinge_nodes=np.zeros((0, 4), int), k_ref=2.0, a=1.0)
>>> [t.name for t in terms], hinge["C"] == 2.0 * C_DEFAULT
(['bars', 'paper hinges'], True)
"""

from __future__ import annotations

import functools

import numpy as np

from springfem.elements import bars, hinges
from springfem.energy.assembly import Term
from springfem.lattices.validation import STIFFNESS_RANGE

__all__ = ["sheet_terms", "default_C", "default_k_theta", "C_DEFAULT", "K_THETA_DEFAULT",
           "C_DIVISOR", "HINGE_RANGE"]

#: The reference study's paper-hinge constant is ``C = k a^2 / C_DIVISOR``.
C_DIVISOR = 3000.0
C_DEFAULT = 1.0 / C_DIVISOR
"""Default paper-hinge constant, in units of k a^2."""
K_THETA_DEFAULT = 1e-3
"""Default dihedral-hinge stiffness, in units of k a^2 (per rad^2)."""
#: Hinge constants over ``a^2`` that the energies can take: the spring stiffnesses' range
#: (:data:`~springfem.lattices.validation.STIFFNESS_RANGE`), its lower end widened so that the
#: defaults (``C_DEFAULT k a^2``, ``K_THETA_DEFAULT k a^2``) hold for every ``k`` in it.
HINGE_RANGE = (STIFFNESS_RANGE[0] * min(C_DEFAULT, K_THETA_DEFAULT), STIFFNESS_RANGE[1])


def default_C(k, a):
    """Default paper-hinge constant ``k a^2 / 3000`` (energy) for stiffness k, spacing a."""
    return k * a**2 / C_DIVISOR


def default_k_theta(k, a):
    """Default dihedral stiffness ``1e-3 k a^2`` (energy per rad^2) for stiffness k, spacing a."""
    return K_THETA_DEFAULT * k * a**2


def positive(name, value):
    """A finite positive scalar (as float) or array (as ndarray); ValueError naming ``name``."""
    value = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(value)) or np.any(value <= 0):
        raise ValueError(f"{name} must be positive and finite")
    return float(value) if value.ndim == 0 else value


def _in_range(name, value, a):
    """``value`` (a hinge constant, energy) unless ``value / a^2`` leaves
    :data:`HINGE_RANGE`; ValueError naming ``name``."""
    lo, hi = HINGE_RANGE
    rel = np.asarray(value) / a**2
    if np.any(rel < lo) or np.any(rel > hi):
        raise ValueError(f"{name} / a^2 must lie in [{lo:g}, {hi:g}] (a stiffness that far "
                         f"from 1 overflows or vanishes when squared), got {name} up to "
                         f"{float(np.max(value)):g} and down to {float(np.min(value)):g} at "
                         f"a = {a:g}: rescale the units")
    return value


def sheet_terms(springs, stiffness, rest_length, *, bending=None, hinge_nodes=None,
                points=None, k_ref=1.0, a=1.0, C=None, k_theta=None, theta0=None, offset=1.1):
    """The bar term of the springs and, with ``bending``, the hinge term.

    Parameters
    ----------
    springs : ndarray of int, shape (S, 2)
        Node pairs of the bars.
    stiffness, rest_length : float or ndarray, shape (S,)
        Bar stiffness (energy / length^2) and rest length (length).
    bending : {None, "paper", "dihedral"}
        Hinge energy: ``C / (offset + n1 . n2)`` or ``1/2 k_theta (theta - theta0)^2``.
    hinge_nodes : ndarray of int, shape (H, 4), optional
        Hinges (a, b, c, d) of :mod:`springfem.elements.hinges` (required with ``bending``).
    points : ndarray, shape (N, 3), optional
        Positions the default dihedral rest angles ``theta0`` are measured at.
    k_ref, a : float
        Stiffness and spacing the defaults scale with: ``C = k a^2 / 3000``
        (:func:`default_C`), ``k_theta = 1e-3 k a^2`` (:func:`default_k_theta`).
    C : float, optional
        Paper-hinge constant (energy); default :func:`default_C`.
    k_theta : float or array_like, shape (H,), optional
        Dihedral stiffness (energy per rad^2); default :func:`default_k_theta`.
    theta0 : float or array_like, shape (H,), optional
        Dihedral rest angles (rad); default the angles at ``points``.
    offset : float
        The 1.1 of the paper hinge.

    Returns
    -------
    terms : list of springfem.energy.assembly.Term
        ``"bars"``, then ``"paper hinges"`` or ``"dihedral hinges"`` with bending.
    hinge : dict
        The hinge parameters used: ``C``, ``k_theta``, ``theta0`` (None where not used;
        ``theta0`` broadcast to shape (H,)).
    """
    terms = [Term("bars", springs, bars.evaluate, (stiffness, rest_length),
                  psd_kernel=functools.partial(bars.evaluate, psd=True))]
    hinge = {"C": None, "k_theta": None, "theta0": None}
    if bending == "paper":
        hinge["C"] = _in_range("C", positive("C", default_C(k_ref, a) if C is None else C), a)
        terms.append(Term("paper hinges", hinge_nodes, hinges.paper_evaluate, (hinge["C"],),
                          {"offset": float(offset)}))
    elif bending == "dihedral":
        k_theta = default_k_theta(k_ref, a) if k_theta is None else k_theta
        hinge["k_theta"] = _in_range("k_theta", positive("k_theta", k_theta), a)
        if theta0 is None:
            theta0 = hinges.dihedral_angle(points[hinge_nodes]) if len(hinge_nodes) else 0.0
        hinge["theta0"] = np.broadcast_to(np.asarray(theta0, dtype=float), (len(hinge_nodes),))
        terms.append(Term("dihedral hinges", hinge_nodes, hinges.dihedral_evaluate,
                          (hinge["k_theta"], hinge["theta0"])))
    elif bending is not None:
        raise ValueError(f"bending must be None, 'paper' or 'dihedral', got {bending!r}")
    return terms, hinge
