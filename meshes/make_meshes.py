"""Generate the sample meshes in this folder (no gmsh needed).

- ``disk.msh``: a disk of radius 5a, gmsh format 2.2 (ASCII). A centre node and rings of
  radius r a with 6 r nodes (r = 1..5, 91 nodes, 150 triangles), triangulated by
  Delaunay: nearly equilateral triangles (angles 47 to 84 degrees, edges a to 1.37a,
  median 1.045a), a round rim of 30 nodes, all 61 interior nodes with six neighbours.
- ``strip.obj``: the 3 x 20 triangular lattice of :func:`springfem.lattices.equilateral`.

Run from anywhere: ``python meshes/make_meshes.py``. Output is deterministic.
"""

from pathlib import Path

import meshio
import numpy as np
from scipy.spatial import Delaunay

HERE = Path(__file__).resolve().parent


def disk_mesh(rings=5, a=1.0):
    """Points (N, 3) and counter-clockwise triangles (T, 3) of a ring-built disk."""
    xy = [np.zeros((1, 2))]
    for r in range(1, rings + 1):
        phi = 2 * np.pi * np.arange(6 * r) / (6 * r)
        xy.append(r * a * np.column_stack([np.cos(phi), np.sin(phi)]))
    xy = np.concatenate(xy)
    tri = Delaunay(xy).simplices.astype(np.int64)
    u, v = xy[tri[:, 1]] - xy[tri[:, 0]], xy[tri[:, 2]] - xy[tri[:, 0]]
    cw = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0] < 0
    tri[cw] = tri[cw][:, [0, 2, 1]]
    tri = tri[np.lexsort(tri.T[::-1])]  # a stable order, independent of Qhull's
    return np.column_stack([xy, np.zeros(len(xy))]), tri


def strip_mesh(rows=3, cols=20):
    """Points and triangles of the rows x cols triangular lattice."""
    from springfem.lattices import equilateral

    lat = equilateral(rows, cols)
    return lat.points, np.array(lat.triangles)


def main():
    points, tri = disk_mesh()
    tags = [np.ones(len(tri), dtype=np.int64)]
    disk = meshio.Mesh(points, [("triangle", tri)],
                       cell_data={"gmsh:physical": tags, "gmsh:geometrical": tags})
    meshio.write(HERE / "disk.msh", disk, file_format="gmsh22", binary=False)
    points, tri = strip_mesh()
    meshio.write(HERE / "strip.obj", meshio.Mesh(points, [("triangle", tri)]))
    # The von Mises truss: supports at (-1, 0, 0) and (1, 0, 0), apex at (0, 0, 0.5); the
    # support-support edge is a spring between two fixed nodes and never stretches.
    truss = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    meshio.write(HERE / "truss.vtu", meshio.Mesh(truss, [("triangle", np.array([[0, 1, 2]]))]))
    print(f"wrote disk.msh ({len(disk.points)} nodes), strip.obj ({len(points)} nodes) "
          "and truss.vtu (3 nodes)")


if __name__ == "__main__":
    main()
