"""Files out of a lattice: VTU snapshots, PVD time series and off-screen PNG renders.

Results are plain data: a VTU written here opens in ParaView or any VTK
reader, and it carries the springs, rest lengths, stiffnesses and kinds, so
:func:`read_vtu` turns it back into a lattice. VTU goes through meshio; the
PVD index, which meshio does not write, is a few lines of :mod:`xml.etree`.
pyvista is needed only by :func:`snapshot_png`, which imports it itself.

Layout of a VTU written by :func:`write_vtu`
--------------------------------------------
cells
    a ``"triangle"`` block (the lattice's triangles) followed by a ``"line"``
    block (its springs, in spring order); an empty block is left out.
point data
    ``displacement`` (x - reference), ``height`` (z), ``force`` (-gradient),
    then the lattice's own ``point_data``, then the caller's; bool arrays are
    stored as uint8 named ``"<name>:bool"`` (VTU has no bool type).
cell data
    ``rest_length``, ``stiffness``, ``spring_kind``, ``strain`` and
    ``spring_energy`` belong to the springs; ``normal`` to the triangles.
    VTK stores every cell array on every cell, so an array is padded on the
    block it does not describe: with NaN, or with -1 for integer arrays
    (``spring_kind``), which cannot hold NaN.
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

__all__ = ["write_vtu", "write_series", "snapshot_png", "read_vtu"]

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


def _pad(blocks, sizes):
    """Spread {block: array} over every block, padding with NaN (or -1 for integers)."""
    first = next(iter(blocks.values()))
    dtype = np.result_type(*(a.dtype for a in blocks.values()))
    if np.issubdtype(dtype, np.signedinteger):
        fill = -1
    else:
        fill, dtype = np.nan, np.result_type(dtype, np.float64)
    return [
        np.asarray(blocks[b], dtype=dtype)
        if b in blocks
        else np.full((size, *first.shape[1:]), fill, dtype=dtype)
        for b, size in sizes.items()
    ]


def to_mesh(lattice, x=None, *, reference=None, gradient=None, point_data=None, cell_data=None):
    """Return the :class:`meshio.Mesh` that :func:`write_vtu` writes (same parameters)."""
    n = lattice.n_nodes
    points = _node_array(lattice.points, n, "lattice.points")
    if x is None:
        x, ref = points, None
    else:
        x_is_ref = x is (lattice.points if reference is None else reference)
        x = _node_array(x, n, "x")
        ref = (
            None
            if x_is_ref
            else (points if reference is None else _node_array(reference, n, "reference"))
        )
    sizes = {"triangle": lattice.n_triangles, "line": lattice.n_springs}
    sizes = {b: size for b, size in sizes.items() if size > 0}
    conn = {"triangle": lattice.triangles, "line": lattice.springs}
    cells = [(b, np.asarray(conn[b], dtype=np.int64)) for b in sizes]
    cdata = _cell_data(lattice, x, sizes, cell_data)
    return meshio.Mesh(
        x,
        cells,
        point_data=_point_data(lattice, x, ref, gradient, point_data),
        cell_data={name: _pad(blocks, sizes) for name, blocks in cdata.items()},
    )


# -- public writers ---------------------------------------------------------------------


def write_vtu(
    path, lattice, x=None, *, reference=None, gradient=None, point_data=None, cell_data=None
):
    """Write one VTU snapshot of `lattice` at positions `x`, through meshio.

    Parameters
    ----------
    path : str or Path
        File to write; parent directories are created.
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
        Extra point arrays.
    cell_data : dict, optional
        Extra cell arrays, each either an (S,...) array (one value per spring) or a
        (T,...) array (one per triangle), told apart by length, or a dict
        ``{"line": array, "triangle": array}`` naming the block(s) explicitly.

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    ValueError
        For an array of the wrong shape, non-finite positions, a cell array whose
        length matches no block (or both), or a name that clashes with another array.

    Notes
    -----
    Cell arrays cover every cell of the file, so each is padded on the block it
    does not describe: NaN for float arrays, -1 for integer ones (see the module
    docstring for the full layout).

    Examples
    --------
    >>> import tempfile, pathlib, meshio
    >>> from springfem.lattices import equilateral
    >>> lat = equilateral(3, 3)
    >>> x = lat.points * [1.1, 1.0, 1.0]
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     p = write_vtu(pathlib.Path(tmp) / "out" / "sheet.vtu", lat, x)
    ...     sorted(meshio.read(p).point_data)
    ['col', 'displacement', 'height', 'row']
    """
    path = Path(path)
    mesh = to_mesh(
        lattice,
        x,
        reference=reference,
        gradient=gradient,
        point_data=point_data,
        cell_data=cell_data,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    meshio.write(path, mesh, file_format="vtu")
    return path


def write_series(path, lattice, frames, *, times=None, **kwargs):
    """Write a time series as ``<stem>_0000.vtu``, ... plus a PVD index at `path`.

    Frames are consumed one at a time, so `frames` may be a generator that
    produces each configuration as it is computed.

    Parameters
    ----------
    path : str or Path
        The ``.pvd`` index; the VTU files go in the same directory.
    lattice : Lattice
    frames : iterable
        Each item is either positions x, or a dict of :func:`write_vtu` keyword
        arguments with the positions under ``"x"`` (e.g. ``{"x": x, "gradient": g}``).
    times : sequence of float, optional
        Time of each frame; default 0, 1, 2, ...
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
    >>> frames = (lat.points * [1 + 0.1 * k, 1, 1] for k in range(3))
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     p = write_series(pathlib.Path(tmp) / "run.pvd", lat, frames, times=[0, 0.5, 1])
    ...     sorted(f.name for f in p.parent.iterdir())
    ['run.pvd', 'run_0000.vtu', 'run_0001.vtu', 'run_0002.vtu']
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
        name = f"{path.stem}_{k:04d}.vtu"
        write_vtu(path.with_name(name), lattice, frame, **args)
        entries.append((float(t), name))
    if not entries:
        raise ValueError("write_series needs at least one frame")
    if next(clock, None) is not None and times is not None:
        raise ValueError(f"times has more entries than the {len(entries)} frames")
    _write_pvd(path, entries)
    return path


def _write_pvd(path, entries):
    """Write a ParaView collection listing (time, relative file name) pairs."""
    root = ET.Element(
        "VTKFile",
        type="Collection",
        version="0.1",
        byte_order="LittleEndian" if sys.byteorder == "little" else "BigEndian",
    )
    collection = ET.SubElement(root, "Collection")
    for t, name in entries:
        ET.SubElement(collection, "DataSet", timestep=repr(t), group="", part="0", file=name)
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


def read_vtu(path):
    """Read a VTU written by :func:`write_vtu` back into a lattice.

    Parameters
    ----------
    path : str or Path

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

    mesh = meshio.read(path)
    x = np.asarray(mesh.points, dtype=float)
    point_data = {name: np.asarray(a) for name, a in mesh.point_data.items()}
    reference = x - point_data["displacement"] if "displacement" in point_data else x.copy()
    own = {k: a for k, a in point_data.items() if k not in DERIVED_POINT_DATA}
    spring_data = {k: a for k, a in mesh.cell_data.items() if k in SPRING_DATA}
    source = meshio.Mesh(reference, mesh.cells, point_data=own, cell_data=spring_data)
    return from_mesh(source), x, point_data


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


def _render_png(path, lattice, x, values, label, window_size, title, springs, view="oblique"):
    """Render with pyvista off screen and save to `path`; raise on any failure."""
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
            img = pl.screenshot(str(path))
        finally:
            pl.close()
    if img is None or img.shape[:2] != (height, width) or np.ptp(img) == 0:
        path.unlink(missing_ok=True)
        shape = None if img is None else img.shape
        raise RuntimeError(f"blank or missing image (shape {shape})")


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
    ValueError
        For positions or scalars of the wrong shape, or an unknown scalar name.
    """
    if view not in _VIEWS:
        raise ValueError(f"view must be one of {_VIEWS}, got {view!r}")
    path = Path(path)
    x = lattice.points if x is None else x
    x = _node_array(x, lattice.n_nodes, "x")
    values, label = _point_scalars(lattice, x, scalars)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        _render_png(path, lattice, x, values, label, window_size, title, springs, view)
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
    return path
