"""VTU snapshots and PVD time series of a lattice, written through meshio and read back.

Results are plain data: a VTU written here opens in ParaView or any VTK
reader, and it carries the springs, rest lengths, stiffnesses and kinds, so
:func:`read_vtu` turns it back into a lattice. VTU goes through meshio; the
PVD index, which meshio does not write, is a few lines of :mod:`xml.etree`.

Layout of a snapshot written by :func:`write_vtu`
--------------------------------------------------
``NAME.vtu`` (surface)
    the lattice's triangles; point data ``displacement`` (x - reference),
    ``height`` (z), ``force`` (-gradient), then the lattice's own ``point_data``,
    then the caller's (bool arrays are stored as uint8 named ``"<name>:bool"``:
    VTU has no bool type); cell data ``normal`` and the caller's triangle arrays.
``NAME_springs.vtu`` (springs)
    the springs as lines, in spring order; cell data ``rest_length``,
    ``stiffness``, ``spring_kind``, ``strain``, ``spring_energy`` and the caller's
    spring arrays.
``NAME.vtm``
    a multiblock of the two (blocks ``surface`` and ``springs``), what ParaView
    opens as one dataset.

Each file carries only the arrays of its own cells (nothing padded with NaN),
and all carry the lattice spacing ``lattice_a``, the hinge constants of the model
written with it (:func:`state_fields`) and the caller's run metadata as VTK field data
(its strings, such as the scene, in the ``.vtm`` only: meshio cannot read VTK string
arrays). :func:`springfem.lattices.from_mesh` reads the ``.vtu`` (with its springs file
beside it) or the ``.vtm`` back as the same lattice. A series
(:func:`write_series`) writes the two VTU files per frame, referenced by the PVD
as parts 0 and 1 of each time step. Every file is written under a temporary
name and renamed when complete (:func:`springfem.io.atomic_files`).
"""

from __future__ import annotations

import itertools
import sys
from collections.abc import Mapping
from pathlib import Path
from xml.etree import ElementTree as ET

import meshio
import numpy as np

from springfem.io.atomic import atomic_files
from springfem.io.meshes import DERIVED_POINT_DATA, SPRING_DATA, to_meshes
from springfem.lattices import from_mesh
from springfem.lattices.snapshot import SPACING_FIELD
from springfem.lattices.snapshot import springs_path as _springs_file

__all__ = ["write_vtu", "write_series", "read_vtu", "read_field_data", "vtu_files",
           "series_files", "state_fields"]




# -- field data (run metadata) ------------------------------------------------------------


def _field_arrays(field_data, strings=True):
    """XML elements of VTK field data: numbers as Float64/Int64, strings as String arrays
    (left out with ``strings=False``: meshio cannot read VTK string arrays)."""
    arrays = []
    for name, value in (field_data or {}).items():
        if value is None or (isinstance(value, str) and not strings):
            continue
        if isinstance(value, str):
            codes = " ".join(str(b) for b in value.encode("utf-8")) + " 0"
            el = ET.Element("Array", type="String", Name=name, NumberOfTuples="1",
                            format="ascii")
            el.text = codes
        else:
            a = np.atleast_1d(np.asarray(value))
            if a.dtype == bool:
                a = a.astype(np.uint8)
            if a.ndim != 1 or not (np.issubdtype(a.dtype, np.number)):
                raise ValueError(f"field_data {name!r}: expected a string, a number or a list "
                                 f"of numbers, got {value!r}")
            kind = "Int64" if np.issubdtype(a.dtype, np.integer) else "Float64"
            a = a.astype(np.int64 if kind == "Int64" else np.float64)
            el = ET.Element("DataArray", type=kind, Name=name, NumberOfTuples=str(a.size),
                            format="ascii")
            el.text = " ".join(repr(v) for v in a.tolist())
        arrays.append(el)
    return arrays


def state_fields(lattice, model=None):
    """The field data that makes a snapshot load back as the same lattice and hinges.

    Parameters
    ----------
    lattice : Lattice
    model : Model, optional
        Its hinges: ``paper_C`` (one value or one per hinge, in the order of
        :meth:`Lattice.hinges`) and ``paper_offset`` for paper bending;
        ``dihedral_k_theta`` (one value or one per hinge) and ``dihedral_theta0`` (one per
        hinge) for dihedral bending.

    Returns
    -------
    dict
        ``lattice_a`` (the spacing), then the hinge fields.

    Examples
    --------
    >>> from springfem import Model, lattices
    >>> lat = lattices.equilateral(3, 3)
    >>> state_fields(lat, Model(lat, "paper", C=0.01))
    {'lattice_a': 1.0, 'paper_C': 0.01, 'paper_offset': 1.1}
    """
    out = {SPACING_FIELD: float(lattice.a)}
    bending = None if model is None else model.bending
    if bending is None:
        return out
    if model.n_nodes != lattice.n_nodes:
        raise ValueError(f"model has {model.n_nodes} nodes, the lattice {lattice.n_nodes}: "
                         "give the model of this lattice")
    if bending == "paper":
        out.update(paper_C=_one_or_each(model.C),
                   paper_offset=float(getattr(model, "offset", 1.1)))
        return out
    out["dihedral_k_theta"] = _one_or_each(model.k_theta)
    out["dihedral_theta0"] = np.broadcast_to(np.asarray(model.theta0, dtype=float),
                                             (model.n_hinges,)).copy()
    return out


def _one_or_each(value):
    """A hinge constant as a float (one for all hinges) or a flat array (one per hinge)."""
    value = np.asarray(value, dtype=float)
    return float(value) if value.ndim == 0 else value.ravel()


def _with_state(lattice, model, field_data):
    """``field_data`` with the :func:`state_fields` added (ValueError on a name of theirs)."""
    state = state_fields(lattice, model)
    clash = sorted(set(state) & set(field_data or {}))
    if clash:
        raise ValueError(f"field_data {clash[0]!r} is a name springfem writes itself (the state "
                         f"of the lattice: {', '.join(state)}): rename it")
    return {**(field_data or {}), **state}


def _add_field_data(path, field_data):
    """Insert the numeric field data into the VTU file meshio wrote at ``path``."""
    arrays = _field_arrays(field_data, strings=False)
    if not arrays:
        return
    tree = ET.parse(path)
    grid = tree.getroot().find("UnstructuredGrid")
    block = ET.Element("FieldData")
    block.extend(arrays)
    grid.insert(0, block)
    tree.write(path, encoding="utf-8", xml_declaration=True)


def vtu_files(path):
    """The files :func:`write_vtu` writes for ``path``: surface, springs, multiblock.

    Examples
    --------
    >>> [p.name for p in vtu_files("out/sheet.vtu")]
    ['sheet.vtu', 'sheet_springs.vtu', 'sheet.vtm']
    """
    path = Path(path)
    return [path, _springs_file(path), path.with_suffix(".vtm")]


def _write_vtm(path, blocks, field_data=None):
    """A ``vtkMultiBlockDataSet`` file naming (block name, relative file) pairs, with the
    whole field data (strings too: VTK reads them, meshio does not read .vtm)."""
    root = ET.Element("VTKFile", type="vtkMultiBlockDataSet", version="1.0",
                      byte_order="LittleEndian" if sys.byteorder == "little" else "BigEndian")
    mb = ET.SubElement(root, "vtkMultiBlockDataSet")
    for j, (name, file) in enumerate(blocks):
        ET.SubElement(mb, "DataSet", index=str(j), name=name, file=file)
    arrays = _field_arrays(field_data)
    if arrays:
        ET.SubElement(root, "FieldData").extend(arrays)
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


def _write_parts(path, meshes, field_data, vtm):
    """Write the surface and springs files of ``path`` (and the .vtm), all or nothing."""
    surface, springs, multiblock = vtu_files(path)
    finals = [surface, springs] + ([multiblock] if vtm else [])
    surface.parent.mkdir(parents=True, exist_ok=True)
    with atomic_files(*finals) as tmps:
        for tmp, key in zip(tmps, ("surface", "springs")):
            meshio.write(tmp, meshes[key], file_format="vtu")
            _add_field_data(tmp, field_data)
        if vtm:
            _write_vtm(tmps[2], [("surface", surface.name), ("springs", springs.name)],
                       field_data)
    return surface, springs


def write_vtu(
    path, lattice, x=None, *, reference=None, gradient=None, point_data=None, cell_data=None,
    field_data=None, model=None,
):
    """Write a snapshot of `lattice` at positions `x`: surface, springs and a multiblock.

    Three files (:func:`vtu_files`), written under temporary names and renamed together
    once all are complete (a full disk or a crash leaves the previous files as they were):
    ``path`` the surface (triangles, every point array, the triangle arrays),
    ``<stem>_springs.vtu`` the springs (lines, the spring arrays) and ``<stem>.vtm`` a
    multiblock of the two (blocks ``surface`` and ``springs``), which ParaView opens as
    one. No array is padded onto cells it does not describe.

    Parameters
    ----------
    path : str or Path
        The surface file (``.vtu``); parent directories are created.
    lattice : Lattice
        Supplies triangles, springs, rest lengths, stiffnesses, kinds and ``point_data``.
    x : (N, 3) or (3N,) float array, optional
        Node positions; default ``lattice.points``.
    reference : (N, 3) or (3N,) float array, optional
        Positions ``displacement`` is measured from; default ``lattice.points``.
        ``displacement`` is left out when `x` is not given or is the reference array itself.
    gradient : (N, 3) or (3N,) float array, optional
        Energy gradient at `x`; written as point data ``force = -gradient``.
    point_data : dict of (N,) or (N, k) arrays, optional
        Extra point arrays (on the surface).
    cell_data : dict, optional
        Extra cell arrays, each either an (S,...) array (one value per spring) or a
        (T,...) array (one per triangle), told apart by length, or a dict
        ``{"line": array, "triangle": array}`` naming the block(s) explicitly.
    field_data : dict, optional
        Run metadata written as VTK field data: numbers, booleans (as 0/1) and lists of
        numbers in all three files, strings (VTK string arrays) in the ``.vtm`` only (so
        that meshio still reads the VTU files). springfem adds ``lattice_a`` (the
        spacing) and, with ``model``, the hinge constants (:func:`state_fields`).
    model : Model, optional
        The model of the state: its bending and hinge constants are written too, so that
        :func:`springfem.lattices.from_mesh` gives back a lattice whose ``saved_bending``
        rebuilds the same energy.

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    ValueError
        For an array of the wrong shape, non-finite positions, a cell array whose
        length matches no block (or both), or a name that clashes with another array.
    OSError
        If a file cannot be written (the previous files are kept).

    Examples
    --------
    >>> import tempfile, pathlib, meshio
    >>> from springfem.lattices import equilateral
    >>> lat = equilateral(3, 3)
    >>> x = lat.points * [1.1, 1.0, 1.0]
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     p = write_vtu(pathlib.Path(tmp) / "out" / "sheet.vtu", lat, x)
    ...     sorted(meshio.read(p).point_data), sorted(f.name for f in p.parent.iterdir())
    (['col', 'displacement', 'height', 'row'], ['sheet.vtm', 'sheet.vtu', 'sheet_springs.vtu'])
    """
    meshes = to_meshes(lattice, x, reference=reference, gradient=gradient,
                       point_data=point_data, cell_data=cell_data)
    _write_parts(Path(path), meshes, _with_state(lattice, model, field_data), vtm=True)
    return Path(path)


def write_series(path, lattice, frames, *, times=None, **kwargs):
    """Write a time series: per frame a surface and a springs VTU, plus a PVD index at `path`.

    Frame ``k`` is ``<stem>_<kkkk>.vtu`` (surface) and ``<stem>_<kkkk>_springs.vtu``
    (springs), parts 0 and 1 of its time step in the PVD. Frames are consumed one at a
    time, so `frames` may be a generator that produces each configuration as it is
    computed. Every file is written under a temporary name and renamed when complete.

    Parameters
    ----------
    path : str or Path
        The ``.pvd`` index; the VTU files go in the same directory.
    lattice : Lattice
    frames : iterable
        Each item is either positions x, or a dict of :func:`write_vtu` keyword
        arguments with the positions under ``"x"`` (e.g. ``{"x": x, "gradient": g}``).
    times : sequence of float, optional
        Time of each frame, e.g. the protocol's own parameter (imposed height, squeeze
        strength, arc length); default 0, 1, 2, ...
    **kwargs
        Passed to every :func:`write_vtu` call (``model`` too); a frame's dict overrides
        them.

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    ValueError
        If `path` does not end in ``.pvd``, there are no frames, or `times` and
        `frames` differ in length (VTU files already written are kept).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from springfem.lattices import equilateral
    >>> lat = equilateral(3, 3)
    >>> frames = (lat.points * [1 + 0.1 * k, 1, 1] for k in range(2))
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     p = write_series(pathlib.Path(tmp) / "run.pvd", lat, frames, times=[0, 0.5])
    ...     sorted(f.name for f in p.parent.iterdir())
    ['run.pvd', 'run_0000.vtu', 'run_0000_springs.vtu', 'run_0001.vtu', 'run_0001_springs.vtu']
    """
    path = Path(path)
    if path.suffix.lower() != ".pvd":
        raise ValueError(f"series index must end in .pvd, got {path.name!r}")
    if times is not None and hasattr(times, "__len__") and hasattr(frames, "__len__"):
        if len(times) != len(frames):
            raise ValueError(f"{len(times)} times given for {len(frames)} frames")
    clock = itertools.count() if times is None else iter(times)
    entries = []
    for k, frame in enumerate(frames):
        t = next(clock, None)
        if t is None:
            raise ValueError(f"times has {k} entries but there are more frames")
        args = dict(kwargs)
        if isinstance(frame, Mapping):
            args.update(frame)
            frame = args.pop("x", None)
        field = _with_state(lattice, args.pop("model", None), args.pop("field_data", None))
        meshes = to_meshes(lattice, frame, **args)
        surface, springs = _write_parts(path.with_name(f"{path.stem}_{k:04d}.vtu"), meshes,
                                        field, vtm=False)
        entries += [(float(t), surface.name, 0), (float(t), springs.name, 1)]
    if not entries:
        raise ValueError("write_series needs at least one frame")
    if next(clock, None) is not None and times is not None:
        raise ValueError(f"times has more entries than the {len(entries) // 2} frames")
    with atomic_files(path) as (tmp,):
        _write_pvd(tmp, entries)
    return path


def series_files(path):
    """Every file of a series written by :func:`write_series`: the PVD, then its pieces."""
    path = Path(path)
    root = ET.parse(path).getroot()
    return [path] + [path.with_name(d.get("file")) for d in root.iter("DataSet")]


def _write_pvd(path, entries):
    """Write a ParaView collection listing (time, relative file name, part) triples."""
    root = ET.Element(
        "VTKFile",
        type="Collection",
        version="0.1",
        byte_order="LittleEndian" if sys.byteorder == "little" else "BigEndian",
    )
    collection = ET.SubElement(root, "Collection")
    for t, name, part in entries:
        ET.SubElement(collection, "DataSet", timestep=repr(t), group="", part=str(part),
                      file=name)
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


def read_vtu(path):
    """Read a snapshot written by :func:`write_vtu` back into a lattice.

    Parameters
    ----------
    path : str or Path
        The surface ``.vtu`` (its ``<stem>_springs.vtu`` is read too) or the ``.vtm``.

    Returns
    -------
    lattice : Lattice
        Built by :func:`springfem.lattices.from_mesh` at the reference positions
        ``x - displacement`` (equal to the written reference up to rounding), with
        the file's springs, rest lengths, stiffnesses and kinds, its spacing and (for a
        file written with a model) ``saved_bending``. Its ``point_data`` holds every
        point array except the derived ``displacement``, ``height`` and ``force`` (the
        lattice's own and any extras cannot be told apart). To load the state itself
        (the lattice at the stored positions), use :func:`springfem.lattices.from_mesh`.
    x : (N, 3) float array
        The positions stored in the file.
    point_data : dict of arrays
        Every point array in the file.
    """
    path = Path(path)
    if path.suffix.lower() == ".vtm":
        files = {d.get("name"): path.with_name(d.get("file"))
                 for d in ET.parse(path).getroot().iter("DataSet")}
        surface_path, springs_path = files["surface"], files["springs"]
    else:
        surface_path, springs_path = vtu_files(path)[:2]
    surface, springs = meshio.read(surface_path), meshio.read(springs_path)
    x = np.asarray(surface.points, dtype=float)
    point_data = {name: np.asarray(a) for name, a in surface.point_data.items()}
    reference = x - point_data["displacement"] if "displacement" in point_data else x.copy()
    own = {k: a for k, a in point_data.items() if k not in DERIVED_POINT_DATA}
    cells = [*surface.cells, *springs.cells]
    spring_data = {k: [np.zeros(len(c)) for c in surface.cells] + list(a)
                   for k, a in springs.cell_data.items() if k in SPRING_DATA}
    source = meshio.Mesh(reference, cells, point_data=own, cell_data=spring_data,
                         field_data=dict(surface.field_data))
    return from_mesh(source), x, point_data


def read_field_data(path):
    """The run metadata (VTK field data) of a file written by :func:`write_vtu`.

    The ``.vtm`` holds all of it; each ``.vtu`` the numbers (meshio, which reads the VTU
    files, cannot read VTK string arrays).

    Returns
    -------
    dict
        Name -> str for string arrays, float or int for one value, list for several.
    """
    out = {}
    root = ET.parse(path).getroot()
    grid = root if root.get("type") == "vtkMultiBlockDataSet" else root.find("UnstructuredGrid")
    block = grid.find("FieldData") if grid is not None else None
    for el in [] if block is None else list(block):
        text = (el.text or "").split()
        if el.get("type") == "String":
            out[el.get("Name")] = bytes(int(c) for c in text[:-1]).decode("utf-8")
            continue
        cast = int if el.get("type", "").startswith(("Int", "UInt")) else float
        values = [cast(v) for v in text]
        out[el.get("Name")] = values[0] if len(values) == 1 else values
    return out
