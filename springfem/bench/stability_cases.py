"""The cases of ``springfem bench stability``: stiff and extreme inputs, and what each expects.

Each :class:`Case` names a group (stiffness, geometry, scale, bad start), a builder
``build(quick) -> Setup`` (the model, the start, the tolerance and how runs are compared)
and what must happen: converge (every run, agreeing, with the warning ``match`` if given) or
be rejected with a ValueError whose message matches ``match``. :data:`CASES` is the suite, in
the order of the report; :mod:`springfem.bench.stability` runs and judges it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

import springfem
from springfem import lattices as L
from springfem.solvers.starts import flat_start

__all__ = ["Case", "Setup", "CASES", "MINIMA_DIFFER", "AGREE_X", "capture", "sheet", "noisy"]

#: Converged runs agree when their aligned max node distance is below this (units of a).
AGREE_X = 1e-6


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


def sheet(quick, seed=0, **kw):
    return L.random(_side(quick), _side(quick), seed=seed, **kw)


def noisy(lat, seed=0):
    return flat_start(lat, 1e-3, seed=seed)


def capture(build):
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
        lat = sheet(quick)
        return _paper(lat, noisy(lat), C=C)
    return build


def edge_spring_case(ratio):
    def build(quick):
        lat = sheet(quick)
        ref = springfem.relax(springfem.Model(lat, bending="paper"), noisy(lat))
        lat = L.with_edge_springs(lat, ratio=ratio, reference=ref.x)
        return _paper(lat, noisy(lat, seed=1))
    return build


def spread_stiffness(quick):
    """Bar stiffnesses log-uniform over 8 decades, 1e-4 ... 1e4 k."""
    lat = sheet(quick)
    k = 10.0 ** np.random.default_rng(0).uniform(-4, 4, lat.n_springs)
    lat = L.Lattice(lat.points, lat.triangles, lat.springs, lat.rest_length, k, a=lat.a)
    return _paper(lat, noisy(lat))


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
        return _paper(lat, noisy(lat))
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
        lat = sheet(quick)
        keep = ~np.all(lat.springs == [0, 1], axis=1)
        lat = L.Lattice(lat.points, lat.triangles, lat.springs[keep], lat.rest_length[keep],
                        1.0, a=lat.a)
        setup = Setup(springfem.Model(lat, bending=bending), noisy(lat))
        if bending:
            # The node hangs on a mode of curvature ~1e-12 k: at |g| = gtol its position is
            # fixed only to |g| / 1e-12 a, so agreement between backends needs the same path
            # to round-off, which only the exact subproblem (a direct solve per step) gives.
            setup.options = {"newton": {"subproblem": "exact"}}
        return setup
    return build


def orphan_node(quick):
    """A node joined by one spring and in no triangle."""
    lat = sheet(quick)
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
    return _paper(lat, noisy(lat))


def scaled(a, scale_gtol=True):
    """The sheet of spacing ``a`` (bending C = k a^2 / 3000 scales with it) against a = 1."""
    def build(quick):
        base = sheet(quick)
        lat = sheet(quick, a=a)
        setup = _paper(lat, a * noisy(base))
        setup.gtol = 1e-10 * a if scale_gtol else 1e-10
        if scale_gtol:
            setup.reference = _reference(springfem.Model(base, bending="paper"), noisy(base))
            setup.transform = lambda x: x / a
        return setup
    return build


def translated(quick):
    """The sheet moved by 1e8 a: gradients carry round-off eps 1e8 k a ~ 2e-8 k a, so the
    default gtol cannot be reached; the shape must still match to 100 ulps of 1e8."""
    base = sheet(quick)
    model = springfem.Model(base, bending="paper")
    setup = Setup(model, noisy(base) + 1e8, agree_tol=100 * np.finfo(float).eps * 1e8,
                  compare_all=True)
    setup.reference = _reference(model, noisy(base))
    setup.transform = lambda x: x - 1e8
    return setup


def float32_start(quick):
    lat = sheet(quick)
    setup = _paper(lat, noisy(lat).astype(np.float32))
    setup.reference = _reference(setup.model, noisy(lat).astype(np.float32).astype(float))
    setup.transform = lambda x: x
    return setup


def float32_lattice(quick):
    lat = sheet(quick)
    lat = L.Lattice(lat.points.astype(np.float32), lat.triangles, lat.springs, lat.rest_length,
                    1.0)
    return _paper(lat, noisy(lat))


def coincident(quick):
    lat = sheet(quick)
    x = noisy(lat)
    x[1] = x[0]
    return _paper(lat, x)


def collapsed(quick):
    lat = sheet(quick)
    return _paper(lat, np.zeros((lat.n_nodes, 3)))


def nan_start(quick):
    lat = sheet(quick)
    x = noisy(lat)
    x[3, 1] = np.nan
    return _paper(lat, x)


def huge_energy(max_radius=None):
    """Flat-plus-noise start stretched about its centroid until the bar energy is about
    1e12 k a^2, with newton's default trust radii or a larger cap (and rtol for flow)."""
    def build(quick):
        lat = sheet(quick)
        x = noisy(lat)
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
