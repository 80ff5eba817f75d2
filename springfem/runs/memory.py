"""A memory estimate of a scene, checked against the memory available before a run starts.

The estimate follows the measured peak memory of assembling and factorising the Hessian of
a sheet with edge springs and paper hinges (``benchmarks/SCALING.md``, ``springfem bench
scaling``): the factor's fill grows like N log2 N (nested dissection), and the measured
peak resident memory is about :data:`BYTES_PER_NODE_LOG2N` bytes times N log2 N between
1e5 and 1e6 nodes (1.27 GB at 99856 nodes, 4.03 GB at 315844, 13.6 GB at 1e6), plus the
interpreter and libraries (:data:`BASE_BYTES`). It is an order of magnitude, meant to refuse
a scene that cannot fit long before it allocates, not to predict the peak.

Examples
--------
>>> round(estimate_bytes(10**6) / 1e9)  # GB; measured: 13.6 GB peak
14
"""

from __future__ import annotations

import math

from springfem.errors import SceneError
from springfem.protocols.registry import protocol_work

__all__ = ["estimate_bytes", "available_bytes", "check_scene", "scene_nodes",
           "BYTES_PER_NODE_LOG2N", "BASE_BYTES"]

#: Peak bytes per N log2 N (measured 683-766 from 1e5 to 1e6 nodes, benchmarks/SCALING.md).
BYTES_PER_NODE_LOG2N = 700.0
#: The interpreter, numpy, scipy and CHOLMOD loaded (about 80 MB measured at 100 nodes).
BASE_BYTES = 100e6
#: Bytes of one state a protocol keeps: N positions of three float64.
STATE_BYTES_PER_NODE = 24


def estimate_bytes(n_nodes):
    """Estimated peak memory (bytes) of relaxing a sheet of ``n_nodes`` nodes."""
    n = max(int(n_nodes), 2)
    return BASE_BYTES + BYTES_PER_NODE_LOG2N * n * math.log2(n)


def available_bytes():
    """``MemAvailable`` of ``/proc/meminfo`` in bytes, or None where there is none."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def scene_nodes(scene):
    """(number of nodes, the keys that set it) of a resolved scene."""
    lat = scene["lattice"]
    if lat["type"] == "mesh":
        mesh = getattr(scene, "mesh", None)
        return (None if mesh is None else mesh.n_nodes), "[lattice] file"
    if lat.get("periodic"):
        per_cell = 1 if lat["type"] == "equilateral" else 6 if lat.get("rotate") else 3
        return per_cell * lat["cells"][0] * lat["cells"][1], "[lattice] cells"
    return lat["rows"] * lat["cols"], "[lattice] rows, cols"


def check_scene(scene, limit=None):
    """Refuse a scene whose estimated memory exceeds ``limit`` (default: available memory).

    Parameters
    ----------
    scene : dict
        A resolved scene (:func:`springfem.scene.load_scene`).
    limit : float, optional
        Bytes the run may use; default :func:`available_bytes` (no check when unknown).

    Raises
    ------
    SceneError
        Naming ``[lattice] rows, cols`` (or ``cells``, or ``file``), the estimate and the
        limit; or the ``[protocol]`` keys when the states the protocol keeps
        (:func:`springfem.protocols.registry.protocol_work`) make it too much.
    """
    limit = available_bytes() if limit is None else float(limit)
    n, key = scene_nodes(scene)
    if n is None or limit is None:
        return
    need = estimate_bytes(n)
    if need > limit:
        raise SceneError(key, f"{_sheet(scene, n)} needs about {need / 1e9:.3g} GB, more than "
                              f"the {limit / 1e9:.3g} GB available; use a smaller sheet, or "
                              "--max-memory GB to allow more")
    work = protocol_work(scene, n)
    kept = work.states * n * STATE_BYTES_PER_NODE
    if need + kept > limit:
        raise SceneError(work.keys, f"the {work.states:.3g} states the run keeps ({n} nodes "
                                    f"each) need about {(need + kept) / 1e9:.3g} GB, more than "
                                    f"the {limit / 1e9:.3g} GB available; ask for fewer "
                                    "steps, or --max-memory GB to allow more")


def _sheet(scene, n):
    """``a 4 x 4 sheet (16 nodes)``, ``a 2 x 1 cells sheet (...)`` or ``a mesh of N nodes``."""
    lat = scene["lattice"]
    if lat["type"] == "mesh":
        return f"a mesh of {n} nodes"
    size = (f"{lat['rows']} x {lat['cols']}" if "rows" in lat
            else " x ".join(map(str, lat.get("cells", []))) + " cells")
    return f"a {size} sheet ({n:.3g} nodes)"
