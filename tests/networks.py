"""Spring networks on a jittered cubic grid and their Hessians: test matrices for the
linear-algebra and trust-region tests (``tests/solvers``)."""

import numpy as np
import scipy.sparse as sp

# the 13 neighbour offsets of a cubic grid with face and body diagonals (each pair once)
OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                    if (i, j, k) > (0, 0, 0)])


def network(shape=(8, 8, 4), seed=0, jitter=0.2):
    """Positions (N, 3) and springs (S, 2) of a jittered cubic grid with diagonal springs."""
    rng = np.random.default_rng(seed)
    idx = np.indices(shape).reshape(3, -1).T
    x = idx + jitter * rng.uniform(-1, 1, idx.shape)
    number = np.ravel_multi_index(idx.T, shape)
    springs = []
    for off in OFFSETS:
        nb = idx + off
        ok = np.all((nb >= 0) & (nb < shape), axis=1)
        springs.append(np.c_[number[ok], np.ravel_multi_index(nb[ok].T, shape)])
    return x, np.concatenate(springs)


def spring_hessian(x, springs, seed=0):
    """Hessian of harmonic springs at rest: blocks k n n^T, assembled COO -> CSR."""
    k = np.random.default_rng(seed).uniform(0.5, 1.5, len(springs))
    n = x[springs[:, 1]] - x[springs[:, 0]]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    blk = k[:, None, None] * n[:, :, None] * n[:, None, :]
    nodes = springs[:, [0, 1]]
    sign = np.array([[1, -1], [-1, 1]])
    vals = sign[None, :, :, None, None] * blk[:, None, None]  # (S, 2, 2, 3, 3)
    rows = 3 * nodes[:, :, None, None, None] + np.arange(3)[:, None]
    cols = 3 * nodes[:, None, :, None, None] + np.arange(3)[None, :]
    rows, cols = np.broadcast_arrays(rows, cols, vals)[:2]
    N = 3 * len(x)
    return sp.coo_matrix((vals.ravel(), (rows.ravel(), cols.ravel())), shape=(N, N)).tocsr()


def clamped_network(shape=(8, 8, 4), seed=0):
    """SPD Hessian of a spring network whose x = 0 face is clamped, and the free dofs."""
    x, springs = network(shape, seed)
    H = spring_hessian(x, springs, seed)
    free = np.flatnonzero(np.repeat(x[:, 0] > 0.5, 3))
    return H[free][:, free].tocsr(), x, free


def rhs(n, seed=1):
    return np.random.default_rng(seed).standard_normal(n)


def extremes(w):
    """Smallest eigenvalue, the next distinct one (1e-6 relative gap) and the largest."""
    return w[0], w[np.argmax(w > w[0] + 1e-6 * (w[-1] - w[0]))], w[-1]
