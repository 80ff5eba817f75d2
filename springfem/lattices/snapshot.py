"""springfem's own snapshots, read back: which files make one, and the lattice they hold.

:func:`springfem.io.write_vtu` writes a state as ``NAME.vtu`` (the surface: triangles and
point arrays), ``NAME_springs.vtu`` (the springs as lines, with their rest lengths,
stiffnesses and kinds) and ``NAME.vtm`` (the multiblock of both that ParaView opens). The
spacing and the hinges' constants go in as VTK field data (:data:`SPACING_FIELD`,
:data:`HINGE_FIELDS`). This module is what :func:`springfem.lattices.from_mesh` needs to
know of that layout to rebuild the very lattice that was written; the writer takes its
names from here.
"""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET

import meshio
import numpy as np

__all__ = ["DERIVED_POINT_DATA", "SPRING_DATA", "BOOL_SUFFIX", "SPACING_FIELD", "HINGE_FIELDS",
           "springs_path", "snapshot_parts", "combine", "saved_bending"]

#: Point arrays the writer derives from the positions, reference and gradient (not the
#: lattice's own: left out when a snapshot is read back).
DERIVED_POINT_DATA = ("displacement", "height", "force")
#: Spring arrays of the lattice itself, written so that the file reads back into a lattice.
SPRING_DATA = ("rest_length", "stiffness", "spring_kind")
#: Bool point data is written as uint8 under ``name + BOOL_SUFFIX`` (VTU has no bool).
BOOL_SUFFIX = ":bool"
#: Field data holding the lattice spacing ``a``.
SPACING_FIELD = "lattice_a"
#: Field data of the bending the state was written with -> the Model keyword it restores.
#: ``paper_C`` marks paper hinges, ``dihedral_k_theta`` dihedral ones (each one value, or
#: one per hinge in the order of :meth:`Lattice.hinges`, as ``dihedral_theta0`` always is).
HINGE_FIELDS = {"paper_C": "C", "paper_offset": "offset", "dihedral_k_theta": "k_theta",
                "dihedral_theta0": "theta0"}


def springs_path(path):
    """The springs file beside the surface file ``path``: ``NAME_springs.vtu``.

    Examples
    --------
    >>> springs_path("out/sheet.vtu").name
    'sheet_springs.vtu'
    """
    path = Path(path)
    return path.with_name(f"{path.stem}_springs.vtu")


def snapshot_parts(path):
    """The (surface, springs) files of a snapshot at ``path``, or None if it is not one.

    A ``.vtm`` must name its blocks ``surface`` and ``springs`` (as springfem writes it); a
    ``.vtu`` is a snapshot when its ``NAME_springs.vtu`` lies beside it.

    Raises
    ------
    ValueError
        For a ``.vtm`` that is not springfem's, or whose files are missing.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".vtu":
        springs = springs_path(path)
        return (path, springs) if springs.is_file() else None
    if suffix != ".vtm":
        return None
    try:
        blocks = {d.get("name"): d.get("file") for d in ET.parse(path).getroot().iter("DataSet")}
    except ET.ParseError as err:
        raise ValueError(f"{path.name} is not a readable .vtm ({err})") from None
    if not {"surface", "springs"} <= set(blocks) or None in blocks.values():
        raise ValueError(f"{path.name} is not a multiblock written by springfem (blocks "
                         f"'surface' and 'springs'; it has {sorted(map(str, blocks))}): give "
                         "its surface .vtu, or read it with pyvista and pass the mesh")
    parts = tuple(path.with_name(blocks[name]) for name in ("surface", "springs"))
    for part in parts:
        if not part.is_file():
            raise ValueError(f"{path.name} names {part.name}, which is not there: keep the "
                             "three files of a snapshot together")
    return parts


def combine(surface, springs, springs_name="the springs file"):
    """One :class:`meshio.Mesh` of a snapshot's surface and springs meshes.

    Parameters
    ----------
    surface, springs : meshio.Mesh
        The two files as meshio reads them.
    springs_name : str
        Named in the error message.

    Returns
    -------
    meshio.Mesh
        The surface's points and triangle blocks, then the springs' line blocks with their
        :data:`SPRING_DATA` (zeros on the triangle blocks), the surface's point data without
        :data:`DERIVED_POINT_DATA`, and the surface's field data.

    Raises
    ------
    ValueError
        If the springs file holds no springs or other points than the surface.
    """
    if not any(b.type == "line" for b in springs.cells) or "rest_length" not in springs.cell_data:
        raise ValueError(f"{springs_name} holds no springs with rest lengths")
    if np.shape(springs.points) != np.shape(surface.points) or not np.array_equal(
            springs.points, surface.points):
        raise ValueError(f"{springs_name} has other points than the surface: both must come "
                         "from one write (or remove the springs file to rebuild the springs "
                         "from the mesh edges)")
    cells = [*surface.cells, *springs.cells]
    cell_data = {name: [np.zeros(len(b)) for b in surface.cells] + list(springs.cell_data[name])
                 for name in SPRING_DATA if name in springs.cell_data}
    point_data = {k: a for k, a in surface.point_data.items() if k not in DERIVED_POINT_DATA}
    return meshio.Mesh(surface.points, cells, point_data=point_data, cell_data=cell_data,
                       field_data=dict(surface.field_data))


def saved_bending(field_data, n_hinges):
    """The :class:`~springfem.energy.model.Model` bending keywords a snapshot holds, or None.

    Parameters
    ----------
    field_data : dict of str to array_like
        The file's field data (``meshio.Mesh.field_data``).
    n_hinges : int
        Hinges of the lattice: a per-hinge array of another length is an error.

    Returns
    -------
    dict or None
        ``{"bending": "paper", "C": float or (H,) array, "offset": float}`` or
        ``{"bending": "dihedral", "k_theta": float or (H,) array, "theta0": (H,) array}``;
        None without hinge fields.

    Examples
    --------
    >>> saved_bending({"paper_C": [0.001], "paper_offset": [1.1]}, 9)
    {'bending': 'paper', 'C': 0.001, 'offset': 1.1}
    >>> saved_bending({"energy": [0.5]}, 9) is None
    True
    """
    values = {kw: np.asarray(field_data[name], dtype=float).ravel()
              for name, kw in HINGE_FIELDS.items() if name in field_data}
    if "C" in values:
        out, keys = {"bending": "paper"}, ("C", "offset")
    elif "k_theta" in values:
        out, keys = {"bending": "dihedral"}, ("k_theta", "theta0")
    else:
        return None
    for kw in keys:
        if kw not in values:
            continue
        v = values[kw]
        per_hinge = kw == "theta0"
        if len(v) != n_hinges and (per_hinge or len(v) != 1):
            raise ValueError(f"field data {_FIELD_OF[kw]} has {len(v)} values for "
                             f"{n_hinges} hinges: the file does not match its mesh")
        out[kw] = float(v[0]) if len(v) == 1 and not per_hinge else v
    return out


_FIELD_OF = {kw: name for name, kw in HINGE_FIELDS.items()}
