"""Files out of a lattice: VTU snapshots, PVD time series and off-screen PNG renders.

One concern per module, re-exported here:

- :mod:`springfem.io.meshes`: the meshio meshes of a snapshot (:func:`to_meshes`) and the
  arrays derived for them (:func:`spring_strain_energy`, :func:`triangle_normals`);
- :mod:`springfem.io.vtu`: VTU/VTM snapshots and PVD series, written and read back
  (:func:`write_vtu`, :func:`write_series`, :func:`read_vtu`, :func:`read_field_data`,
  :func:`vtu_files`, :func:`series_files`); the layout of the files is described there;
- :mod:`springfem.io.png`: PNG renders with pyvista, which only :func:`snapshot_png` needs
  (it imports it itself);
- :mod:`springfem.io.atomic`: every file is written under a temporary name and renamed when
  complete (:func:`atomic_files`).
"""

from springfem.io.atomic import atomic_files
from springfem.io.meshes import (
    BOOL_SUFFIX,
    DERIVED_CELL_DATA,
    DERIVED_POINT_DATA,
    SPRING_DATA,
    spring_strain_energy,
    to_meshes,
    triangle_normals,
)
from springfem.io.png import snapshot_png
from springfem.io.vtu import (
    read_field_data,
    read_vtu,
    series_files,
    vtu_files,
    write_series,
    write_vtu,
)

__all__ = ["write_vtu", "write_series", "snapshot_png", "read_vtu", "read_field_data",
           "vtu_files", "series_files", "atomic_files", "to_meshes", "spring_strain_energy",
           "triangle_normals", "DERIVED_POINT_DATA", "SPRING_DATA", "DERIVED_CELL_DATA",
           "BOOL_SUFFIX"]
