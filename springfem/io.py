"""Files out of a lattice: VTU snapshots, PVD time series and off-screen PNG renders.

Results are plain data: a VTU written here opens in ParaView or any VTK
reader, and it carries the springs, rest lengths, stiffnesses and kinds, so
:func:`read_vtu` turns it back into a lattice. VTU goes through meshio; the
PVD index, which meshio does not write, is a few lines of :mod:`xml.etree`.
pyvista is needed only by :func:`snapshot_png`, which imports it itself.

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
and all carry the caller's run metadata as VTK field data (its strings, such as the
scene, in the ``.vtm`` only: meshio cannot read VTK string arrays). A series
(:func:`write_series`) writes the two VTU files per frame, referenced by the PVD
as parts 0 and 1 of each time step. Every file is written under a temporary
name and renamed when complete (:func:`atomic_files`).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import sys
import warnings
from collections.abc import Mapping
from pathlib import Path
from xml.etree import ElementTree as ET

import meshio
import numpy as np

from springfem.lattices import spring_lengths

__all__ = ["write_vtu", "write_series", "snapshot_png", "read_vtu", "read_field_data",
           "vtu_files", "series_files", "atomic_files"]

#: Point arrays that :func:`write_vtu` derives from x, reference and gradient.
DERIVED_POINT_DATA = ("displacement", "height", "force")
#: Spring arrays of the lattice itself, written so that the file reads back into a lattice.
SPRING_DATA = ("rest_length", "stiffness", "spring_kind")
#: Cell arrays that :func:`write_vtu` derives from x.
DERIVED_CELL_DATA = ("strain", "spring_energy", "normal")
#: Bool point data is written as uint8 under ``name + BOOL_SUFFIX``, as
#: ``Lattice.to_meshio`` does; ``springfem.lattices.from_mesh`` turns it back into bool.
BOOL_SUFFIX = ":bool"


# -- geometry ---------------------------------------------------------------------------


def _node_array(a, n, name, *, finite=True):
    """Return `a` as a float (n, 3) array; accept (n, 3) or flat (3n,)."""
    a = np.asarray(a, dtype=float)
    if a.shape == (3 * n,):
        a = a.reshape(n, 3)
    if a.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3) or ({3 * n},), got {a.shape}")
    if finite and not np.isfinite(a).all():
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        raise ValueError(f"{name} is not finite at {bad.size} node(s), first {bad[:5].tolist()}")
    return a


def spring_strain_energy(x, springs, rest_length, stiffness):
    """Return per-spring strain ``(L - l) / l`` and energy ``k (L - l)**2 / 2``.

    Parameters
    ----------
    x : (N, 3) float array
        Node positions.
    springs : (S, 2) int array
        End nodes of each spring.
    rest_length, stiffness : (S,) float arrays
        ``l`` and ``k`` of each spring.

    Returns
    -------
    strain, energy : (S,) float arrays
        A spring of zero rest length has infinite (or NaN) strain.
    """
    dL = spring_lengths(springs, x) - rest_length
    with np.errstate(divide="ignore", invalid="ignore"):
        strain = dL / rest_length
    return strain, 0.5 * stiffness * dL**2


def triangle_normals(x, triangles):
    """Return the (T, 3) unit normals of `triangles` at positions `x` (NaN if degenerate)."""
    p0, p1, p2 = (x[triangles[:, k]] for k in range(3))
    n = np.cross(p1 - p0, p2 - p0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return n / np.linalg.norm(n, axis=1, keepdims=True)


# -- assembling the meshio.Mesh ---------------------------------------------------------


def _per_item(a, n, what):
    """Check that `a` holds one value (or one row) for each of `n` items."""
    a = np.asarray(a)
    if a.ndim not in (1, 2) or a.shape[0] != n:
        raise ValueError(f"{what} must have shape ({n},) or ({n}, k), got {a.shape}")
    return a


def _put(dst, name, value, what):
    if name in dst:
        raise ValueError(f"{what} {name!r} clashes with an array of that name already written")
    dst[name] = value


def _point_data(lattice, x, reference, gradient, extra):
    n = lattice.n_nodes
    out = {}
    if reference is not None:
        out["displacement"] = x - reference
    out["height"] = x[:, 2].copy()
    if gradient is not None:
        out["force"] = -_node_array(gradient, n, "gradient", finite=False)
    for source, what in ((lattice.point_data, "lattice point_data"), (extra, "point_data")):
        for name, a in (source or {}).items():
            a = _per_item(a, n, f"{what} {name!r}")
            if a.dtype == bool:  # VTU has no bool: the convention of Lattice.to_meshio
                name, a = name + BOOL_SUFFIX, a.astype(np.uint8)
            _put(out, name, a, what)
    return out


def _block_of(name, a, sizes):
    """Decide from its length which block a user cell array describes."""
    a = np.asarray(a)
    hits = [b for b, size in sizes.items() if a.ndim in (1, 2) and a.shape[0] == size]
    if len(hits) == 1:
        return {hits[0]: a}
    want = " or ".join(f"{b} ({size},...)" for b, size in sizes.items())
    if hits:
        raise ValueError(
            f"cell_data {name!r} of length {a.shape[0]} is ambiguous: the lattice has as many "
            f"springs as triangles; pass {{'line': array}} or {{'triangle': array}} instead"
        )
    raise ValueError(f"cell_data {name!r} has shape {a.shape}, expected one of {want}")


def _cell_data(lattice, x, sizes, extra):
    """Return {name: {block: array}} for the blocks in `sizes`."""
    out = {}
    if "line" in sizes:
        strain, energy = spring_strain_energy(
            x, lattice.springs, lattice.rest_length, lattice.stiffness
        )
        for name in SPRING_DATA:
            out[name] = {"line": np.asarray(getattr(lattice, name))}
        out["strain"] = {"line": strain}
        out["spring_energy"] = {"line": energy}
    if "triangle" in sizes:
        out["normal"] = {"triangle": triangle_normals(x, lattice.triangles)}
    for name, value in (extra or {}).items():
        if isinstance(value, Mapping):
            unknown = set(value) - set(sizes)
            if unknown:
                raise ValueError(f"cell_data {name!r}: no {sorted(unknown)} block to put it on")
            blocks = {
                b: _per_item(a, sizes[b], f"cell_data {name!r}[{b!r}]") for b, a in value.items()
            }
            if len({a.shape[1:] for a in blocks.values()}) > 1:
                raise ValueError(f"cell_data {name!r}: blocks differ in number of components")
        else:
            blocks = _block_of(name, value, sizes)
        _put(out, name, blocks, "cell_data")
    return out


def _positions(lattice, x, reference):
    """(x, reference or None) as (N, 3) arrays; no reference when x is the reference itself."""
    n = lattice.n_nodes
    points = _node_array(lattice.points, n, "lattice.points")
    if x is None:
        return points, None
    x_is_ref = x is (lattice.points if reference is None else reference)
    x = _node_array(x, n, "x")
    if x_is_ref:
        return x, None
    return x, points if reference is None else _node_array(reference, n, "reference")


def to_meshes(lattice, x=None, *, reference=None, gradient=None, point_data=None,
              cell_data=None):
    """The two :class:`meshio.Mesh` blocks that :func:`write_vtu` writes (same parameters).

    Returns
    -------
    dict
        ``"surface"``: the triangles with every point array and the triangle arrays;
        ``"springs"``: the springs as lines with the spring arrays. No array is padded.
    """
    x, ref = _positions(lattice, x, reference)
    sizes = {"triangle": lattice.n_triangles, "line": lattice.n_springs}
    cdata = _cell_data(lattice, x, {b: n for b, n in sizes.items() if n > 0}, cell_data)
    conn = {"triangle": lattice.triangles, "line": lattice.springs}
    out = {}
    for name, block in (("surface", "triangle"), ("springs", "line")):
        cells = [(block, np.asarray(conn[block], dtype=np.int64).reshape(-1, 3 if block ==
                                                                           "triangle" else 2))]
        data = {k: [np.asarray(v[block])] for k, v in cdata.items() if block in v}
        pdata = _point_data(lattice, x, ref, gradient, point_data) if name == "surface" else {}
        out[name] = meshio.Mesh(x, cells if sizes[block] else [], point_data=pdata,
                                cell_data=data if sizes[block] else {})
    return out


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


# -- atomic files ------------------------------------------------------------------------


def _tmp_name(path):
    """A temporary name beside ``path`` (same folder and suffix), never a written name."""
    import uuid

    return path.with_name(f".tmp-{path.stem}.{uuid.uuid4().hex[:8]}{path.suffix}")


def _commit(pairs):
    """fsync then rename every (temporary, final) pair; on error remove the temporaries."""
    try:
        for tmp, _ in pairs:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        for tmp, final in pairs:
            os.replace(tmp, final)
    except BaseException:
        _discard(pairs)
        raise


def _discard(pairs):
    for tmp, _ in pairs:
        Path(tmp).unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_files(*paths):
    """Write files under temporary names, renamed over ``paths`` only when all are complete.

    Yields the temporary paths (same folders and suffixes). On any error, including a full
    disk, the temporaries are removed and the files at ``paths`` are left as they were.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = pathlib.Path(d) / "a.txt"
    ...     with atomic_files(path) as (tmp,):
    ...         _ = tmp.write_text("complete")
    ...     path.read_text(), sorted(p.name for p in path.parent.iterdir())
    ('complete', ['a.txt'])
    """
    paths = [Path(p) for p in paths]
    pairs = [(_tmp_name(p), p) for p in paths]
    try:
        yield [tmp for tmp, _ in pairs]
    except BaseException:
        _discard(pairs)
        raise
    _commit(pairs)


# -- public writers ---------------------------------------------------------------------


def vtu_files(path):
    """The files :func:`write_vtu` writes for ``path``: surface, springs, multiblock.

    Examples
    --------
    >>> [p.name for p in vtu_files("out/sheet.vtu")]
    ['sheet.vtu', 'sheet_springs.vtu', 'sheet.vtm']
    """
    path = Path(path)
    return [path, path.with_name(f"{path.stem}_springs.vtu"), path.with_suffix(".vtm")]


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
    field_data=None,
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
        that meshio still reads the VTU files).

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
    _write_parts(Path(path), meshes, field_data, vtm=True)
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
        Passed to every :func:`write_vtu` call; a frame's dict overrides them.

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
        field = args.pop("field_data", None)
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
        the file's springs, rest lengths, stiffnesses and kinds. Its ``point_data``
        holds every point array except the derived ``displacement``, ``height``
        and ``force`` (the lattice's own and any extras cannot be told apart).
    x : (N, 3) float array
        The positions stored in the file.
    point_data : dict of arrays
        Every point array in the file.
    """
    from springfem.lattices import from_mesh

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
    source = meshio.Mesh(reference, cells, point_data=own, cell_data=spring_data)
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


# -- PNG ---------------------------------------------------------------------------------


def _point_scalars(lattice, x, scalars):
    """Return (values, label) for the surface colour: a name or an (N,) array."""
    if scalars is None:
        return None, None
    if not isinstance(scalars, str):
        return _per_item(scalars, lattice.n_nodes, "scalars").astype(float), "scalars"
    if scalars == "height":
        values = x[:, 2]
    elif scalars == "displacement":
        values = x - lattice.points
    elif scalars in (lattice.point_data or {}):
        values = np.asarray(lattice.point_data[scalars], dtype=float)
    else:
        names = ["height", "displacement", *(lattice.point_data or {})]
        raise ValueError(f"unknown scalars {scalars!r}; choose one of {names} or pass an array")
    values = np.linalg.norm(values, axis=1) if values.ndim == 2 else values
    return values, scalars


@contextlib.contextmanager
def _headless_gl():
    """Ask VTK for an EGL window when there is no X display, for the duration only.

    VTK >= 9.4 wheels pick X, EGL or OSMesa at run time from VTK_DEFAULT_OPENGL_WINDOW;
    without it, and without a display, they first try X (logging "bad X server
    connection") before falling back. VTK itself falls back to OSMesa when EGL
    cannot start. A value the user has set is left alone.
    """
    key = "VTK_DEFAULT_OPENGL_WINDOW"
    if key in os.environ or not sys.platform.startswith("linux") or os.environ.get("DISPLAY"):
        yield
        return
    os.environ[key] = "vtkEGLRenderWindow"
    try:
        yield
    finally:
        os.environ.pop(key, None)


_VIEWS = ("oblique", "x", "y", "z", "iso")


def _render_png(lattice, x, values, label, window_size, title, springs, view="oblique"):
    """Render with pyvista off screen; return the PNG bytes; raise on any failure."""
    import pyvista as pv

    width, height = (int(s) for s in window_size)
    with _headless_gl():
        pl = pv.Plotter(off_screen=True, window_size=(width, height))
        try:
            color = {"scalars": label, "cmap": "viridis", "scalar_bar_args": {"title": label}}
            color = color if values is not None else {"color": "lightsteelblue"}
            if lattice.n_triangles:
                faces = np.column_stack([np.full(lattice.n_triangles, 3), lattice.triangles])
                surface = pv.PolyData(x, faces=faces.ravel())
                if values is not None:
                    surface.point_data[label] = values
                pl.add_mesh(surface, **color)
            if springs or not lattice.n_triangles:
                lines = np.column_stack([np.full(lattice.n_springs, 2), lattice.springs])
                net = pv.PolyData(x, lines=lines.ravel())
                if lattice.n_triangles:
                    pl.add_mesh(net, color="black", line_width=1)
                else:
                    if values is not None:
                        net.point_data[label] = values
                    pl.add_mesh(net, line_width=2, **color)
            if title:
                pl.add_text(str(title), font_size=12)
            if view == "x":
                pl.view_yz()  # along the x axis: a cylinder's generator, its arc seen end-on
            elif view == "y":
                pl.view_xz()
            elif view == "iso":
                pl.view_isometric()
            else:
                pl.view_xy()
                if view == "oblique":
                    pl.camera.elevation = -35.0
            pl.reset_camera()
            img = pl.screenshot(None, return_img=True)
        finally:
            pl.close()
    if img is None or img.shape[:2] != (height, width) or np.ptp(img) == 0:
        shape = None if img is None else img.shape
        raise RuntimeError(f"blank or missing image (shape {shape})")
    import io as _bytes_io

    from PIL import Image

    buf = _bytes_io.BytesIO()
    Image.fromarray(np.ascontiguousarray(img)).save(buf, format="PNG")
    return buf.getvalue()


def snapshot_png(
    path, lattice, x=None, *, scalars="height", window_size=(1024, 768), title=None, springs=False,
    view="oblique",
):
    """Render the lattice off screen with pyvista and save a PNG.

    The triangles are drawn as a surface coloured by a point scalar; the
    springs are drawn as thin lines when asked for, or when there are no triangles.

    Parameters
    ----------
    path : str or Path
        PNG file to write; parent directories are created.
    lattice : Lattice
    x : (N, 3) or (3N,) float array, optional
        Node positions; default ``lattice.points``.
    scalars : str, (N,) array or None, default "height"
        ``"height"`` (z), ``"displacement"`` (its length, from ``lattice.points``),
        the name of a ``lattice.point_data`` array (its length if a vector),
        an array of values, or None for a plain colour.
    window_size : (int, int), default (1024, 768)
        Image width and height in pixels.
    title : str, optional
        Text drawn in the top-left corner.
    springs : bool, default False
        Overlay the springs.
    view : {"oblique", "x", "y", "z", "iso"}, default "oblique"
        Camera: from above tilted by 35 degrees, along one axis, or isometric.

    Returns
    -------
    Path or None
        `path`, or None when pyvista or off-screen rendering is unavailable: then
        a single RuntimeWarning says why and no PNG is written.

    Raises
    ------
    OSError
        If the rendered PNG cannot be written (it is written under a temporary name and
        renamed, so a full disk leaves the previous file as it was).
    ValueError
        For positions or scalars of the wrong shape, or an unknown scalar name.
    """
    if view not in _VIEWS:
        raise ValueError(f"view must be one of {_VIEWS}, got {view!r}")
    path = Path(path)
    x = lattice.points if x is None else x
    x = _node_array(x, lattice.n_nodes, "x")
    values, label = _point_scalars(lattice, x, scalars)
    try:
        png = _render_png(lattice, x, values, label, window_size, title, springs, view)
    except Exception as exc:  # any import or VTK failure means: no PNG, but no crash
        why = (
            "pyvista cannot be imported"
            if isinstance(exc, ImportError)
            else ("off-screen rendering with pyvista failed")
        )
        warnings.warn(
            f"PNG snapshots are skipped: {why} ({type(exc).__name__}: {exc})",
            RuntimeWarning,
            stacklevel=2,
        )
        return None
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_files(path) as (tmp,):  # a failed write (a full disk) raises OSError
        tmp.write_bytes(png)
    return path
