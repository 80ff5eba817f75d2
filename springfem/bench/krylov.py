"""Krylov backend vs CHOLMOD on sheet Hessians: setup, solve time and CG iterations.

The matrix is the Hessian of a triangular sheet with edge springs and paper bending, flat
plus 1e-3 z-noise, with its first row of nodes clamped (symmetric positive definite; the
thin-plate bending makes it hard for AMG). For each size it prints the AMG setup, a
reuse (refresh of the coarse levels after a 1% change of the matrix), CG iterations and
times with the translations and with the rigid-body modes as near-null space, and the
CHOLMOD analyse + factor + solve times.

Usage: ``springfem bench krylov [--maxiter N] [--no-cholmod] [nodes ...]`` (default
1e4 1e5). ``--maxiter`` caps CG (e.g. to time a fixed number of iterations at 1e6 nodes
rather than a whole solve); ``--no-cholmod`` skips the direct factorisation (about 9 GB at 1e6
nodes). Print-only: nothing is written. Linear-algebra timings depend on the BLAS thread
count: on a loaded machine run with ``OPENBLAS_NUM_THREADS=1``.
"""

import sys
import time

import numpy as np

import springfem
from springfem.solvers.krylov import KrylovFactor, rigid_body_modes
from springfem.solvers.linalg import CholmodFactor, have_cholmod


def sheet_hessian(nodes, seed=0):
    """Clamped sheet Hessian (CSR), free positions (M, 3), free dofs."""
    side = int(round(np.sqrt(nodes)))
    lat = springfem.lattices.with_edge_springs(springfem.lattices.equilateral(side, side))
    model = springfem.Model(lat, bending="paper")
    x = np.array(lat.points, dtype=float)
    x[:, 2] += 1e-3 * np.random.default_rng(seed).standard_normal(len(x))
    _, _, H = model.evaluate(x, 2)
    free = np.arange(3 * side, 3 * len(x))
    return H[free][:, free].tocsr(), x, free


def timed(fn, *args):
    t = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t


def krylov_rows(H, b, label, near_null=None, maxiter=None):
    f = KrylovFactor(cg_tol=1e-10, cg_maxiter=maxiter, near_null=near_null)
    _, t_setup = timed(f.factor, H)
    x, t_solve = timed(f.solve, b)
    res = np.linalg.norm(H @ x - b) / np.linalg.norm(b)
    print(f"  krylov {label:12s} setup {t_setup:7.2f} s  solve {t_solve:7.2f} s  "
          f"CG {f.last_cg_iterations:5d}  converged {f.last_converged}  residual {res:.1e}")
    H2 = H.copy()
    H2.data *= 1.01
    _, t_reuse = timed(f.factor, H2)
    _, t_solve2 = timed(f.solve, b)
    print(f"  krylov {label:12s} reuse {t_reuse:7.2f} s  solve {t_solve2:7.2f} s  "
          f"CG {f.last_cg_iterations:5d}  (reused: {f.last_reused}, nanalyze {f.nanalyze})")


def cholmod_row(H, b):
    if not have_cholmod():
        print("  cholmod: not installed")
        return
    f = CholmodFactor()
    _, t_fac = timed(f.factor, H)
    x, t_solve = timed(f.solve, b)
    res = np.linalg.norm(H @ x - b) / np.linalg.norm(b)
    print(f"  cholmod              analyse+factor {t_fac:7.2f} s  solve {t_solve:7.2f} s  "
          f"nnz(L) {f.nnz_factor():.2e}  residual {res:.1e}")


def add_arguments(p):
    """The options of ``springfem bench krylov``."""
    p.add_argument("nodes", nargs="*", type=lambda s: int(float(s)), default=[10_000, 100_000],
                   help="sheet sizes in nodes (default 1e4 1e5)")
    p.add_argument("--maxiter", type=int, default=None, help="cap on the CG iterations")
    p.add_argument("--no-cholmod", action="store_true",
                   help="skip the direct factorisation")


def run(args):
    """Print the Krylov and CHOLMOD rows of every size; returns 0."""
    maxiter, cholmod = args.maxiter, not args.no_cholmod
    for nodes in args.nodes:
        (H, x, free), t_asm = timed(sheet_hessian, nodes)
        b = np.random.default_rng(1).standard_normal(H.shape[0])
        print(f"{len(x)} nodes, {H.shape[0]} unknowns, nnz {H.nnz:.2e} "
              f"(assembly {t_asm:.1f} s)", flush=True)
        krylov_rows(H, b, "translations", maxiter=maxiter)
        krylov_rows(H, b, "rigid modes", rigid_body_modes(x, free), maxiter)
        if cholmod:
            cholmod_row(H, b)
        sys.stdout.flush()
    return 0
