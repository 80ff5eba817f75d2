"""Off-screen PNG renders of a lattice with pyvista (optional: without it, a warning, no file)."""

from __future__ import annotations

import contextlib
import os
import sys
import warnings
from io import BytesIO
from pathlib import Path

import numpy as np

from springfem.io.atomic import atomic_files
from springfem.io.meshes import node_array, per_item

__all__ = ["snapshot_png", "LABELS", "GOAL_OPACITY"]


#: Colour-bar titles of the named scalars, with their unit: lengths in units of the
#: lattice spacing a (the values are divided by it).
LABELS = {"height": "height z / a", "displacement": "displacement |x - x0| / a"}


def _point_scalars(lattice, x, scalars):
    """Return (values, label) for the surface colour: a name or an (N,) array."""
    if scalars is None:
        return None, None
    if not isinstance(scalars, str):
        return per_item(scalars, lattice.n_nodes, "scalars").astype(float), "scalars"
    if scalars == "height":
        return x[:, 2] / lattice.a, LABELS[scalars]
    if scalars == "displacement":
        return np.linalg.norm(x - lattice.points, axis=1) / lattice.a, LABELS[scalars]
    if scalars in (lattice.point_data or {}):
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


_VIEWS = ("oblique", "x", "x-oblique", "y", "z", "iso")


def _goal_surface(goal):
    """``goal`` checked: (points (M, 3) float, triangles (T, 3) int), or None."""
    if goal is None:
        return None
    try:
        points, triangles = goal
    except (TypeError, ValueError):
        raise ValueError("goal must be a pair (points (M, 3), triangles (T, 3))") from None
    points = np.asarray(points, dtype=float)
    triangles = np.asarray(triangles)
    if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
        raise ValueError(f"goal points must be finite with shape (M, 3), got {points.shape}")
    if triangles.ndim != 2 or triangles.shape[1] != 3 or triangles.dtype.kind not in "iu" or \
            (triangles.size and not (0 <= triangles.min() and triangles.max() < len(points))):
        raise ValueError("goal triangles must be integers of shape (T, 3) indexing its "
                         f"{len(points)} points")
    return points, triangles


#: Opacity of the goal surface drawn behind the sheet.
GOAL_OPACITY = 0.25


def _render_png(lattice, x, values, label, window_size, title, springs, view="oblique",
                goal=None):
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
            if goal is not None:
                points, triangles = goal
                faces = np.column_stack([np.full(len(triangles), 3), triangles])
                pl.add_mesh(pv.PolyData(points, faces=faces.ravel()), color="tan",
                            opacity=GOAL_OPACITY, smooth_shading=True)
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
            if view in ("x", "x-oblique"):
                pl.view_yz()  # along the x axis: a cylinder's generator, its arc seen end-on
                if view == "x-oblique":  # turned and raised: the cylinder's surface shows
                    pl.camera.azimuth, pl.camera.elevation = 30.0, 20.0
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
    from PIL import Image

    buf = BytesIO()
    Image.fromarray(np.ascontiguousarray(img)).save(buf, format="PNG")
    return buf.getvalue()


def snapshot_png(
    path, lattice, x=None, *, scalars="height", window_size=(1024, 768), title=None, springs=False,
    view="oblique", goal=None,
):
    """Render the lattice off screen with pyvista and save a PNG.

    The triangles are drawn as a surface coloured by a point scalar, whose colour bar names
    its unit; the springs are drawn as thin lines when asked for, or when there are no
    triangles; a goal surface, when given, translucent around them.

    Parameters
    ----------
    path : str or Path
        PNG file to write; parent directories are created.
    lattice : Lattice
    x : (N, 3) or (3N,) float array, optional
        Node positions; default ``lattice.points``.
    scalars : str, (N,) array or None, default "height"
        ``"height"`` (z / a) or ``"displacement"`` (its length, from ``lattice.points``,
        over a), ``a`` the lattice spacing (titles in :data:`LABELS`); the name of a
        ``lattice.point_data`` array (its length if a vector), an array of values, or None
        for a plain colour.
    window_size : (int, int), default (1024, 768)
        Image width and height in pixels.
    title : str, optional
        Text drawn in the top-left corner.
    springs : bool, default False
        Overlay the springs.
    view : {"oblique", "x", "x-oblique", "y", "z", "iso"}, default "oblique"
        Camera: from above tilted by 35 degrees, along one axis, along x turned by 30
        degrees about the vertical and raised by 20 (a cylinder along x nearly end-on, its
        surface in view), or isometric.
    goal : (points, triangles), optional
        A surface drawn translucent (opacity :data:`GOAL_OPACITY`), e.g. the goal a sheet
        was shaped on: points (M, 3) in the frame of ``x`` and triangles (T, 3) indexing
        them.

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
        For positions, scalars or a goal of the wrong shape, or an unknown scalar name.
    """
    if view not in _VIEWS:
        raise ValueError(f"view must be one of {_VIEWS}, got {view!r}")
    path = Path(path)
    x = lattice.points if x is None else x
    x = node_array(x, lattice.n_nodes, "x")
    values, label = _point_scalars(lattice, x, scalars)
    goal = _goal_surface(goal)
    try:
        png = _render_png(lattice, x, values, label, window_size, title, springs, view, goal)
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
