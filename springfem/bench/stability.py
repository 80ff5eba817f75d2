"""``springfem bench stability``: stiff and extreme inputs must converge or fail loudly.

Every case builds a model and a start, then relaxes it with every
applicable run (``newton`` and ``flow`` on the ``cholmod``, ``krylov`` and ``scipy``
backends). A run's outcome is one of

- ``converged``: no NaN/Inf anywhere, gradient max-norm <= gtol;
- ``not converged``: ``converged=False`` with the solver's message (a loud failure);
- ``ValueError``: rejected input, with the message;
- ``other minimum``: converged to a minimum (no negative eigenvalue) other than the
  first converged run's;
- ``BUG ...``: a NaN passed on, a stationary point that is not a minimum reported as
  converged, an exception other than ValueError, a missing warning, or converged runs that
  disagree.

At the end point the full Hessian's spectrum is computed (dense ``eigvalsh`` up to 3000
unknowns, else ``eigsh``): lowest and largest eigenvalue, the lowest one above the zero
cluster (rigid and floppy modes) and their ratio, the condition estimate. Eigenvalues below
minus the zero tolerance make a converged run a saddle.

Each case's verdict: ``ok`` (every run converged and they agree), ``minima differ`` (all
converged to minima, not all the same), ``loud`` (some runs failed
loudly, the converged ones agree), ``rejected`` (ValueError as expected), ``FAIL``, or
``KNOWN`` (a failure whose cause is inside the solvers, described in the case's note).

Run: ``springfem bench stability [--out DIR] [--quick] [--cap S] [--only TEXT]``.
"""

from __future__ import annotations

import csv
import re
import sys
import time
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

import springfem
from springfem import host
from springfem import lattices as L
from springfem.geometry import kabsch
from springfem.protocols.shape import flat_start

__all__ = ["Case", "Setup", "CASES", "RUNS", "run_case", "add_arguments", "run"]

#: Every (method, backend) pair tried.
RUNS = (("newton", "cholmod"), ("newton", "krylov"), ("newton", "scipy"),
        ("flow", "cholmod"), ("flow", "krylov"), ("flow", "scipy"))
#: Runs of ``--quick`` and of the tests: krylov costs seconds per run even on tiny sheets.
QUICK_RUNS = (("newton", "cholmod"), ("newton", "scipy"), ("flow", "cholmod"))
#: Converged runs agree when their aligned max node distance is below this (units of a).
AGREE_X = 1e-6
#: Hessians with at most this many rows are diagonalised densely.
DENSE_MAX = 3000
EPS = np.finfo(float).eps

COLUMNS = ("case", "group", "run", "outcome", "nit", "grad_norm", "energy", "lam_min", "lam_max",
           "lam_soft", "cond", "n_neg", "n_zero", "agree", "time_s", "note")


@dataclass
class Setup:
    """What one case relaxes.

    Attributes
    ----------
    model : springfem.Model or None
        None when building the input already raised (``error``).
    x0 : ndarray, shape (N, 3)
    gtol : float
        Absolute gradient max-norm asked for (units of energy / length).
    error : Exception, optional
        Raised while building the lattice or model (the case's input was rejected there).
    build_warnings : list of str
        Warnings raised while building.
    reference : callable, optional
        ``reference(run) -> (N, 3)``: positions every run must reproduce after
        ``transform`` (invariance cases), instead of agreeing with each other.
    transform : callable
        Maps a run's positions into the reference's frame (e.g. divides by the scale).
    scale : float
        Lattice spacing a, the unit of the agreement distance.
    agree_tol : float
        Largest agreement distance accepted (units of ``scale``).
    compare_all : bool
        Also compare runs that did not converge (cases at the round-off floor).
    options : dict {method: dict}
        Extra keyword arguments of :func:`springfem.relax` per method.
    """

    model: object = None
    x0: np.ndarray = None
    gtol: float = 1e-10
    error: Exception | None = None
    build_warnings: list = field(default_factory=list)
    reference: object = None
    transform: object = None
    scale: float = 1.0
    agree_tol: float = AGREE_X
    compare_all: bool = False
    options: dict = field(default_factory=dict)


@dataclass
class Case:
    """One stability case.

    Attributes
    ----------
    name, group : str
    build : callable
        ``build(quick) -> Setup``.
    expect : {"converge", "reject"}
        ``reject``: every run must raise a ValueError whose message matches ``match``.
    match : str
        Regular expression: the ValueError message (``reject``) or a warning that must be
        raised (``converge``), empty for none.
    quick : bool
        Part of ``--quick`` and of the tests.
    known : str
        Why the case is known to fail (a bug outside the validation code), empty if not.
    loose : bool
        The case asks for a loose tolerance on purpose (it checks a warning): saddles and
        disagreements are noted, not failures.
    """

    name: str
    group: str
    build: object
    expect: str = "converge"
    match: str = ""
    quick: bool = False
    known: str = ""
    loose: bool = False


# --------------------------------------------------------------------------------------
# sheets and starts
# --------------------------------------------------------------------------------------


def _side(quick):
    return 5 if quick else 7


def _sheet(quick, seed=0, **kw):
    return L.random(_side(quick), _side(quick), seed=seed, **kw)


def _noisy(lat, seed=0):
    return flat_start(lat, 1e-3, seed=seed)


def _capture(build):
    """Run ``build() -> Setup``, recording its warnings and a ValueError it raises."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            setup = build()
        except ValueError as err:
            setup = Setup(error=err)
    setup.build_warnings = [f"{w.category.__name__}: {w.message}" for w in caught]
    return setup


def _paper(lat, x0, **kw):
    return Setup(springfem.Model(lat, bending="paper", **kw), x0, scale=lat.a)


def bending_case(C):
    def build(quick):
        lat = _sheet(quick)
        return _paper(lat, _noisy(lat), C=C)
    return build


def edge_spring_case(ratio):
    def build(quick):
        lat = _sheet(quick)
        ref = springfem.relax(springfem.Model(lat, bending="paper"), _noisy(lat))
        lat = L.with_edge_springs(lat, ratio=ratio, reference=ref.x)
        return _paper(lat, _noisy(lat, seed=1))
    return build


def spread_stiffness(quick):
    """Bar stiffnesses log-uniform over 8 decades, 1e-4 ... 1e4 k."""
    lat = _sheet(quick)
    k = 10.0 ** np.random.default_rng(0).uniform(-4, 4, lat.n_springs)
    lat = L.Lattice(lat.points, lat.triangles, lat.springs, lat.rest_length, k, a=lat.a)
    return _paper(lat, _noisy(lat))


def _interior_springs(lat, count):
    """``count`` mesh springs spread over the interior, no two in one triangle."""
    boundary = lat.boundary_nodes()
    inner = np.flatnonzero(~boundary[lat.springs].any(axis=1))
    return inner[:: max(1, len(inner) // count)][:count]


def triangle_inequality(margin):
    """Some springs get rest length (1 + margin) times the sum of the two others of one of
    their triangles: ``margin < 0`` just satisfies the triangle inequality, ``> 0`` breaks it."""
    def build(quick):
        lat = L.equilateral(_side(quick), _side(quick))
        rest = lat.rest_length.copy()
        rest[_interior_springs(lat, 3)] = 2.0 * (1.0 + margin)
        lat = L.Lattice(lat.points, lat.triangles, lat.springs, rest, 1.0, a=lat.a)
        return _paper(lat, _noisy(lat))
    return build


def _folded(lat, angle):
    """Points of ``lat`` folded by ``angle`` about the line of its middle row (along x)."""
    x = lat.points.copy()
    y0 = x[lat.point_data["row"] == lat.point_data["row"].max() // 2, 1][0]
    up = x[:, 1] > y0 + 1e-9
    dy = x[up, 1] - y0
    x[up, 1] = y0 + dy * np.cos(angle)
    x[up, 2] = dy * np.sin(angle)
    return x


def folded_shut(bending):
    """Equilateral sheet folded about its middle row to within 1e-4 rad of shut."""
    def build(quick):
        lat = L.equilateral(_side(quick), _side(quick))
        x = _folded(lat, np.pi - 1e-4)
        if bending == "paper":
            return _paper(lat, x)
        folded = lat.copy(points=x)  # rest dihedral angles: folded shut
        model = springfem.Model(folded, bending="dihedral", k_theta=1e-2)
        return Setup(model, x + 1e-3 * np.random.default_rng(0).standard_normal(x.shape))
    return build


def exact_flat(builder):
    def build(quick):
        lat = builder(_side(quick), _side(quick))
        return _paper(lat, lat.points.copy())
    return build


def dangling(bending):
    """Corner node 0 kept in its triangle but joined by one spring only."""
    def build(quick):
        lat = _sheet(quick)
        keep = ~np.all(lat.springs == [0, 1], axis=1)
        lat = L.Lattice(lat.points, lat.triangles, lat.springs[keep], lat.rest_length[keep],
                        1.0, a=lat.a)
        setup = Setup(springfem.Model(lat, bending=bending), _noisy(lat))
        if bending:
            # The node hangs on a mode of curvature ~1e-12 k: at |g| = gtol its position is
            # fixed only to |g| / 1e-12 a, so agreement between backends needs the same path
            # to round-off, which only the exact subproblem (a direct solve per step) gives.
            setup.options = {"newton": {"subproblem": "exact"}}
        return setup
    return build


def orphan_node(quick):
    """A node joined by one spring and in no triangle."""
    lat = _sheet(quick)
    points = np.vstack([lat.points, [[-1.0, 0.0, 0.0]]])
    springs = np.vstack([lat.springs, [[0, lat.n_nodes]]])
    return Setup(L.Lattice(points, lat.triangles, springs, np.r_[lat.rest_length, 1.0], 1.0))


def disconnected(quick):
    """Two random sheets 10 a apart in one lattice (12 rigid modes)."""
    a, b = L.random(4, 4, seed=0), L.random(_side(quick), 4, seed=1)
    points = np.vstack([a.points, b.points + [10.0, 0.0, 0.0]])
    n = a.n_nodes
    lat = L.Lattice(points, np.vstack([a.triangles, b.triangles + n]),
                    np.vstack([a.springs, b.springs + n]), np.r_[a.rest_length, b.rest_length],
                    1.0)
    return _paper(lat, _noisy(lat))


def scaled(a, scale_gtol=True):
    """The sheet of spacing ``a`` (bending C = k a^2 / 3000 scales with it) against a = 1."""
    def build(quick):
        base = _sheet(quick)
        lat = _sheet(quick, a=a)
        setup = _paper(lat, a * _noisy(base))
        setup.gtol = 1e-10 * a if scale_gtol else 1e-10
        if scale_gtol:
            setup.reference = _reference(springfem.Model(base, bending="paper"), _noisy(base))
            setup.transform = lambda x: x / a
        return setup
    return build


def translated(quick):
    """The sheet moved by 1e8 a: gradients carry round-off eps 1e8 k a ~ 2e-8 k a, so the
    default gtol cannot be reached; the shape must still match to 100 ulps of 1e8."""
    base = _sheet(quick)
    model = springfem.Model(base, bending="paper")
    setup = Setup(model, _noisy(base) + 1e8, agree_tol=100 * EPS * 1e8, compare_all=True)
    setup.reference = _reference(model, _noisy(base))
    setup.transform = lambda x: x - 1e8
    return setup


def float32_start(quick):
    lat = _sheet(quick)
    setup = _paper(lat, _noisy(lat).astype(np.float32))
    setup.reference = _reference(setup.model, _noisy(lat).astype(np.float32).astype(float))
    setup.transform = lambda x: x
    return setup


def float32_lattice(quick):
    lat = _sheet(quick)
    lat = L.Lattice(lat.points.astype(np.float32), lat.triangles, lat.springs, lat.rest_length,
                    1.0)
    return _paper(lat, _noisy(lat))


def coincident(quick):
    lat = _sheet(quick)
    x = _noisy(lat)
    x[1] = x[0]
    return _paper(lat, x)


def collapsed(quick):
    lat = _sheet(quick)
    return _paper(lat, np.zeros((lat.n_nodes, 3)))


def nan_start(quick):
    lat = _sheet(quick)
    x = _noisy(lat)
    x[3, 1] = np.nan
    return _paper(lat, x)


def huge_energy(max_radius=None):
    """Flat-plus-noise start stretched about its centroid until the bar energy is about
    1e12 k a^2, with newton's default trust radii or a larger cap (and rtol for flow)."""
    def build(quick):
        lat = _sheet(quick)
        x = _noisy(lat)
        x -= x.mean(axis=0)
        setup = _paper(lat, (1.0 + np.sqrt(2e12 / lat.n_springs)) * x)
        if max_radius is not None:
            setup.options = {"newton": {"max_radius": max_radius},
                             "flow": {"max_radius": max_radius, "rtol": 1e-2}}
        return setup
    return build


def _reference(model, x0):
    """Lazy per-run reference: the same method and backend on the untransformed sheet (a
    transformation must not change the steps a run takes, so not the minimum it finds)."""
    cache = {}

    def ref(run):
        if run not in cache:
            method, backend = run.split("/")
            cache[run] = springfem.relax(model, x0, method=method, backend=backend).x
        return cache[run]
    return ref


MINIMA_DIFFER = (
    "Every case but the scale ones starts from flat plus 1e-3 a of noise (or exactly flat), "
    "near a saddle with many unstable directions. Runs whose steps differ there (Steihaug CG "
    "against the exact shifted Cholesky, the flow against Newton, or a different choice "
    "among degenerate negative-curvature directions at an exactly flat saddle) can end in "
    "different local minima: each such run converged, has no negative Hessian eigenvalue "
    "and no NaN, so it is a correct answer to the question asked, not a wrong one. Which "
    "minimum a relaxation finds is physics that depends on the path; use the flow for the "
    "physical one. Runs that take the same steps (newton on cholmod and scipy) agree to "
    "round-off.")

CASES = [
    *[Case(f"bending C/(k a^2) = {C:g}", "stiffness", bending_case(C),
           quick=C in (1e-6, 1e-2, 1e2)) for C in (1e-8, 1e-6, 1e-4, 1e-2, 1.0, 1e2)],
    *[Case(f"edge springs ratio {r:g}", "stiffness", edge_spring_case(r),
           quick=r in (1e-6, 1e3)) for r in (1e-6, 1e-3, 1e-1, 1.0, 1e3)],
    Case("bar stiffness over 8 decades", "stiffness", spread_stiffness, quick=True),
    Case("rest lengths 1e-3 inside the triangle inequality", "geometry",
         triangle_inequality(-1e-3), quick=True),
    Case("rest lengths 1e-3 beyond the triangle inequality", "geometry",
         triangle_inequality(1e-3), match="triangle inequality", quick=True),
    Case("hinge 1e-4 from folded shut, paper", "geometry", folded_shut("paper"), quick=True),
    Case("hinge 1e-4 from folded shut, dihedral", "geometry", folded_shut("dihedral"),
         quick=True),
    Case("exactly flat random sheet", "geometry", exact_flat(L.random), quick=True),
    Case("exactly flat puckered sheet", "geometry", exact_flat(L.puckered)),
    Case("dangling node (one spring), paper", "geometry", dangling("paper"), quick=True),
    Case("dangling node (one spring), springs only", "geometry", dangling(None)),
    Case("node in no triangle", "geometry", orphan_node, expect="reject",
         match=r"points \[\d+\] belong to no triangle", quick=True),
    Case("disconnected piece", "geometry", disconnected, quick=True),
    Case("a = 1e-6, gtol 1e-10 a", "scale", scaled(1e-6), quick=True),
    Case("a = 1e6, gtol 1e-10 a", "scale", scaled(1e6), quick=True),
    Case("a = 1e-6, default gtol 1e-10", "scale", scaled(1e-6, False), match="absolute gradient",
         quick=True, loose=True),
    Case("a = 1e6, default gtol 1e-10", "scale", scaled(1e6, False), match="round-off"),
    Case("translated by 1e8 a", "scale", translated, match="round-off", quick=True),
    Case("float32 start", "scale", float32_start, match="float32", quick=True),
    Case("float32 lattice points", "scale", float32_lattice, match="float32"),
    Case("two coincident nodes", "bad start", coincident, expect="reject",
         match=r"zero-length bar.*nodes of the first: \[0, 1\]", quick=True),
    Case("all nodes at one point", "bad start", collapsed, expect="reject",
         match="zero-length bar"),
    Case("NaN in positions", "bad start", nan_start, expect="reject",
         match=r"non-finite positions at nodes \[3\]", quick=True),
    Case("start energy 1e12", "bad start", huge_energy(), quick=True),
    Case("start energy 1e12, max_radius 1e8 a (flow rtol 1e-2)", "bad start",
         huge_energy(1e8), quick=True),
]


# --------------------------------------------------------------------------------------
# running and judging
# --------------------------------------------------------------------------------------


def spectrum(model, x):
    """Extreme eigenvalues of the Hessian at ``x``: dict of lam_min, lam_max, lam_soft, cond,
    n_neg, n_zero (zero tolerance: 1e-10 lam_max, raised to the round-off of large coordinates)."""
    H = model.hessian(x)
    if H.shape[0] <= DENSE_MAX:
        w = la.eigvalsh(H.toarray())
    else:  # pragma: no cover - the cases are small
        from springfem.spectrum import largest_eigenvalue, lowest_modes

        w = np.r_[lowest_modes(H, 24)[0], largest_eigenvalue(H)]
    lam_max = float(w[-1])
    extent = float(np.max(np.abs(x))) / max(model.lattice.a, np.finfo(float).tiny)
    zero = abs(lam_max) * max(1e-10, 1e3 * EPS * extent)
    above = w[w > zero]
    soft = float(above[0]) if len(above) else np.nan
    return {"lam_min": float(w[0]), "lam_max": lam_max, "lam_soft": soft,
            "cond": lam_max / soft if len(above) else np.inf,
            "n_neg": int(np.sum(w < -zero)), "n_zero": int(np.sum(np.abs(w) <= zero))}


def _components(lattice):
    """Connected-component label (N,) of every node, through the springs."""
    n = lattice.n_nodes
    s = lattice.springs
    graph = sp.coo_matrix((np.ones(len(s)), (s[:, 0], s[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _distance(x, y, scale, labels):
    """Max node distance of x from y after the best rigid motion of each connected piece,
    in units of ``scale``."""
    worst = 0.0
    for c in np.unique(labels):
        on = labels == c
        R, t, _ = kabsch(x[on], y[on])
        worst = max(worst, float(np.max(np.linalg.norm(x[on] @ R.T + t - y[on], axis=1))))
    return worst / scale


def run_one(setup, method, backend, cap, loose=False):
    """Relax one setup with one run; return a row dict (and the result or None)."""
    row = {"run": f"{method}/{backend}", "nit": "", "grad_norm": "", "energy": "", "agree": ""}
    t0 = time.perf_counter()

    def stop(_):
        return time.perf_counter() - t0 > cap

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = springfem.relax(setup.model, setup.x0, method=method, backend=backend,
                                  gtol_abs=setup.gtol, callback=stop,
                                  **setup.options.get(method, {}))
        except ValueError as err:
            res = None
            row.update(outcome="ValueError", note=str(err))
        except Exception as err:  # a traceback from deep inside: a bug
            res = None
            where = traceback.extract_tb(err.__traceback__)[-1]
            row.update(outcome="BUG: exception",
                       note=f"{type(err).__name__}: {err} ({Path(where.filename).name}:"
                            f"{where.lineno})")
    row["time_s"] = time.perf_counter() - t0
    row["warnings"] = [f"{w.category.__name__}: {w.message}" for w in caught]
    if res is None:
        return row, None
    row.update(nit=int(res.nit), grad_norm=float(res.grad_norm), energy=float(res.energy))
    finite = (np.all(np.isfinite(res.x)) and np.isfinite(res.energy)
              and np.isfinite(res.grad_norm))
    if not finite:
        row.update(outcome="BUG: NaN/Inf in the result", note=res.message)
        return row, None
    row.update(spectrum(setup.model, res.x))
    if res.converged:
        row.update(outcome="converged",
                   note=f"{row['n_neg']} negative eigenvalues (loose gtol)" if row["n_neg"] else "")
        if row["n_neg"] and not loose:
            row.update(outcome="BUG: saddle reported converged",
                       note=f"{row['n_neg']} negative Hessian eigenvalues")
    else:
        capped = " (wall-time cap)" if res.status == 3 else ""
        row.update(outcome="not converged", note=f"{res.message}{capped}")
    return row, res


def _judge_agreement(setup, rows, results, loose):
    """Fill each converged row's ``agree`` (aligned distance / a to its reference, the first
    converged run of its method, or the invariance reference) and flag disagreements."""
    first = {}
    labels = None
    for row, res in zip(rows, results):
        compared = ("converged", "not converged") if setup.compare_all else ("converged",)
        if res is None or row["outcome"] not in compared or "wall-time cap" in row["note"]:
            continue  # a capped run stopped mid-way: its distance means nothing
        labels = _components(setup.model.lattice) if labels is None else labels
        method = row["run"].split("/")[0]
        if setup.reference is not None:
            d = _distance(setup.transform(res.x), setup.reference(row["run"]), 1.0, labels)
        elif method not in first:
            first[method] = res.x
            d = 0.0
        else:
            d = _distance(res.x, first[method], setup.scale, labels)
        row["agree"] = d
        what = "the invariance reference" if setup.reference is not None else \
            "the first converged run"
        if d > setup.agree_tol and not loose and row["outcome"] == "converged" \
                and row["n_neg"] == 0:
            # Started near a saddle, runs that take other steps may end in other minima.
            row.update(outcome="other minimum",
                       note=f"{d:.2e} a from {what}, also a minimum (no negative eigenvalue)")
        elif d > setup.agree_tol and not loose:
            row.update(outcome="BUG: disagrees",
                       note=f"{d:.2e} a from {what} (tolerance {setup.agree_tol:.1e})")


def run_case(case, quick=True, runs=None, cap=60.0):
    """Run one case; return ``(verdict, rows)``.

    Parameters
    ----------
    case : Case
    quick : bool
        Small sheets (5 x 5) rather than 7 x 7.
    runs : sequence of (method, backend), optional
        Default :data:`QUICK_RUNS` when quick, else :data:`RUNS` (cholmod runs are skipped
        without CHOLMOD).
    cap : float
        Wall-time cap per run (s): a capped run is "not converged".

    Returns
    -------
    verdict : str
        ``ok``, ``loud``, ``rejected``, ``FAIL: ...`` or ``KNOWN: ...``.
    rows : list of dict
        One per run, keys :data:`COLUMNS` (without case and group) plus ``warnings``.
    """
    runs = (QUICK_RUNS if quick else RUNS) if runs is None else runs
    if not springfem.linalg.have_cholmod():
        runs = [r for r in runs if r[1] != "cholmod"]
    setup = _capture(lambda: case.build(quick))
    rows, results = [], []
    for method, backend in runs:
        if setup.error is not None:
            row, res = {"run": f"{method}/{backend}", "outcome": "ValueError",
                        "note": f"at build: {setup.error}", "warnings": [], "time_s": 0.0}, None
        else:
            row, res = run_one(setup, method, backend, cap, case.loose)
        row["warnings"] = setup.build_warnings + row["warnings"]
        rows.append(row)
        results.append(res)
    _judge_agreement(setup, rows, results, case.loose)
    return _verdict(case, rows), rows


def _verdict(case, rows):
    problems, known = [], []
    if case.expect == "reject":
        for row in rows:
            if row["outcome"] != "ValueError" or not re.search(case.match, row["note"]):
                problems.append(f"{row['run']}: expected a ValueError matching "
                                f"{case.match!r}, got {row['outcome']} {row['note']!r}")
    else:
        for row in rows:
            if row["outcome"].startswith("BUG") or row["outcome"] == "ValueError":
                problems.append(f"{row['run']}: {row['outcome']} ({row['note']})")
            if row["outcome"] == "other minimum":
                known.append(f"{row['run']} ends in another minimum, {row['agree']:.2g} a away")
            if case.match and not any(re.search(case.match, w) for w in row["warnings"]):
                problems.append(f"{row['run']}: no warning matching {case.match!r}")
    if problems:
        return ("KNOWN: " if case.known else "FAIL: ") + "; ".join(problems[:3])
    if known:
        return "minima differ: " + "; ".join(known[:3]) + ("; ..." if len(known) > 3 else "")
    if case.expect == "reject":
        return "rejected"
    return "ok" if all(r["outcome"] == "converged" for r in rows) else "loud"


# --------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------


def add_arguments(parser):
    """Options of ``springfem bench stability``."""
    parser.add_argument("--out", metavar="DIR", default="benchmarks",
                        help="folder for STABILITY.md and stability.csv (default: benchmarks)")
    parser.add_argument("--quick", action="store_true",
                        help="the fast cases only, 5 x 5 sheets, runs " +
                             ", ".join("/".join(r) for r in QUICK_RUNS))
    parser.add_argument("--cap", type=float, default=60.0, metavar="S",
                        help="wall-time cap per run in seconds (default 60)")
    parser.add_argument("--only", metavar="TEXT", default=None,
                        help="run only the cases whose name contains TEXT")


def _fmt(v):
    if isinstance(v, float):
        return "inf" if v == np.inf else f"{v:.3g}"
    return str(v)


def _markdown(argv, verdicts, table, quick, elapsed):
    lines = [
        "# Stability suite", "",
        "Generated by", "", f"    springfem bench stability {' '.join(argv)}".rstrip(), "",
        f"on {time.strftime('%Y-%m-%d')}, {'5 x 5' if quick else '7 x 7'} sheets unless the case "
        f"says otherwise, in {elapsed:.0f} s on {host.describe()}. Every case starts from the "
        "same positions for "
        "every run; `agree` is the max node distance after rigid alignment, in units of a, "
        "to the first converged run of the same method (invariance cases: to the reference "
        "sheet, scaled or translated back). Eigenvalues are those of the full Hessian at the "
        "end point (units of k); `lam_soft` is the lowest above the zero cluster (rigid and "
        "floppy modes, `n_zero` of them), `cond` = lam_max / lam_soft, `n_neg` the number "
        "below the zero tolerance.", "",
        "Verdicts: ok (all converged and agree), minima differ (all converged to minima, "
        "not all the same one: see below), loud (some runs stopped with converged=False and "
        "a message, no NaN, converged ones agree), rejected (ValueError as expected), FAIL, "
        "KNOWN (a failure inside the solvers, see the notes).", "",
        "## Cases", "", "| case | group | verdict |", "|---|---|---|"]
    for case, verdict in verdicts:
        lines.append(f"| {case.name} | {case.group} | {verdict.replace('|', '/')} |")
    lines += ["", "## Runs", "", "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in table:
        lines.append("| " + " | ".join(_fmt(row.get(c, "")).replace("|", "/") for c in COLUMNS)
                     + " |")
    known = {c.known for c, v in verdicts if v.startswith("KNOWN") and c.known}
    if any(v.startswith("minima differ") for _, v in verdicts):
        lines += ["", "## Minima differ", "", MINIMA_DIFFER]
    if known:
        lines += ["", "## Known failures", ""] + [f"- {k}" for k in sorted(known)]
    return "\n".join(lines) + "\n"


def run(args):
    """Run the suite; write STABILITY.md and stability.csv; 0 if no case FAILs, else 1."""
    argv = ([f"--out {args.out}"] + (["--quick"] if args.quick else [])
            + ([f"--cap {args.cap:g}"] if args.cap != 60.0 else [])
            + ([f"--only {args.only!r}"] if args.only else []))
    cases = [c for c in CASES if (c.quick or not args.quick)
             and (args.only is None or args.only in c.name)]
    if not cases:
        print(f"springfem: error: no case matches {args.only!r}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    verdicts, table = [], []
    for case in cases:
        verdict, rows = run_case(case, quick=args.quick, cap=args.cap)
        verdicts.append((case, verdict))
        for row in rows:
            note = "; ".join([row.get("note", "")] + row.get("warnings", []))
            table.append({**row, "case": case.name, "group": case.group,
                          "note": note.strip("; ")})
        print(f"{case.name:<52} {verdict}", flush=True)
    elapsed = time.perf_counter() - t0
    (out / "STABILITY.md").write_text(_markdown(argv, verdicts, table, args.quick, elapsed))
    with open(out / "stability.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(table)
    print(f"wrote {out / 'STABILITY.md'} and {out / 'stability.csv'}")
    return 1 if any(v.startswith("FAIL") for _, v in verdicts) else 0
