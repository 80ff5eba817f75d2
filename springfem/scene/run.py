"""Running a resolved scene: the protocol's run, then the ``[output]`` files and the result dict.

:func:`run_scene` looks the protocol up (:func:`springfem.scene.schema.protocol`), calls
its ``run`` and writes what ``[output]`` asks for (the opening lines of the text summary
that the relaxing protocols share are :func:`springfem.protocols.base.summary_head`).
"""

from __future__ import annotations

import re
import time
from pathlib import Path

from springfem import io
from springfem.errors import SceneError, StoreError
from springfem.io.atomic import leftover_temporaries, writable_dir
from springfem.protocols.base import gtol_abs
from springfem.scene.schema import load_scene, protocol
from springfem.scene.toml import dumps_toml
from springfem.solvers.relaxation import force_unit
from springfem.version import __version__

__all__ = ["run_scene", "output_paths", "check_outputs", "check_output_names"]


#: Scene PNGs draw the springs over the surface for sheets of at most this many nodes (on
#: larger ones the lines would cover it).
PNG_SPRINGS_MAX = 1000


def _write_outputs(output, out_dir, lattice, model, x, point_data=None, view="oblique",
                   series=None, meta=None, picture=None):
    """Write the ``[output]`` files; return (files, errors).

    ``files``: output name -> path written (every file: ``vtu`` the surface, ``vtu_springs``
    and ``vtm`` beside it, ``pvd`` and its pieces ``pvd_files``); ``errors``: output name ->
    why it could not be written (an OSError: a full disk, say). Each file is written under a
    temporary name and renamed when complete, so a failed write leaves the old file.
    ``picture``: keyword arguments of :func:`springfem.io.snapshot_png` for the PNG (a goal
    surface, a title).
    """
    files, errors = {}, {}

    def attempt(name, write):
        try:
            write()
        except OSError as err:
            errors[name] = f"{type(err).__name__}: {err}"

    if series is not None:
        def write_pvd():
            path = io.write_series(series["path"], lattice, iter(series["frames"]),
                                   times=series.get("times"), reference=series.get("reference"),
                                   model=model)
            pieces = io.series_files(path)
            files.update(pvd=str(path), pvd_files=[str(q) for q in pieces[1:]])
        attempt("pvd", write_pvd)
    if output["vtu"] is not None:
        def write_vtu():
            path = io.write_vtu(out_dir / output["vtu"], lattice, x, gradient=model.gradient(x),
                                point_data=point_data, field_data=meta, model=model)
            surface, springs, vtm = io.vtu_files(path)
            files.update(vtu=str(surface), vtu_springs=str(springs), vtm=str(vtm))
        attempt("vtu", write_vtu)
    if output["png"] is not None:
        def write_png():
            path = io.snapshot_png(out_dir / output["png"], lattice, x, view=view,
                                   springs=lattice.n_nodes <= PNG_SPRINGS_MAX,
                                   **(picture or {}))
            files["png"] = None if path is None else str(path)
        attempt("png", write_png)
    return files, errors


def _metadata(s, result):
    """Run metadata for the VTU field data: what ran, how it ended, the scene."""
    keys = ("protocol", "energy", "grad_norm", "grad_norm_rel", "gtol_abs", "converged", "nit",
            "eta")
    meta = {k: result[k] for k in keys if result.get(k) is not None}
    meta.update(springfem_version=__version__, scene=dumps_toml(s))
    return meta


def output_paths(scene, out_dir):
    """Every file the ``[output]`` table of a resolved scene names, by output name.

    The VTU output is three files (:func:`springfem.io.vtu_files`); a PVD series writes its
    pieces beside the ``.pvd``.
    """
    out_dir = Path(out_dir)
    paths = {}
    for name, rel in scene["output"].items():
        if rel is not None:
            paths[name] = io.vtu_files(out_dir / rel) if name == "vtu" else [out_dir / rel]
    return paths


def _series_frame(pvd, path):
    """The frame whose piece of the series ``pvd`` is ``path`` (both resolved), or None.

    Frame ``k`` of :func:`springfem.io.write_series` is ``<stem>_<k:04d>.vtu`` and
    ``<stem>_<k:04d>_springs.vtu`` beside the ``.pvd``.
    """
    if path.parent != pvd.parent:
        return None
    piece = re.fullmatch(rf"{re.escape(pvd.stem)}_(\d{{4}}|[1-9]\d{{4,}})(?:_springs)?\.vtu",
                         path.name)
    return None if piece is None else int(piece[1])


def check_output_names(scene, out_dir=None):
    """Check that no two ``[output]`` files of a resolved scene are the same file.

    Every file of every output (the three of ``vtu``, ``png``, the ``.pvd`` and every name
    of a piece of its series) against every other, before the run.

    Parameters
    ----------
    scene : Scene
    out_dir : path-like, optional
        The output folder: paths are compared resolved (through symbolic links) inside it;
        without it, as written.

    Raises
    ------
    SceneError
        Naming the ``[output]`` key and the other output that writes the same file.
    """
    files = [(name, path if out_dir is None else path.resolve())
             for name, paths in output_paths(scene, out_dir or ".").items() for path in paths]
    given = scene["output"]
    series = [where for name, where in files if name == "pvd"][:1]
    for j, (name, where) in enumerate(files):
        head = f"{given[name]!r} writes {where}, which "
        for other, there in files[:j]:
            if other != name and there == where:
                raise SceneError(f"[output] {name}", f"{head}[output] {other} = "
                                 f"{given[other]!r} writes too: give them names that differ")
        frame = None if name == "pvd" or not series else _series_frame(series[0], where)
        if frame is not None:
            raise SceneError(f"[output] {name}", f"{head}is also frame {frame} of the series of "
                             f"[output] pvd = {given['pvd']!r}: give them names that differ")


def check_outputs(scene, out_dir):
    """Check, before a run, that every ``[output]`` file can be written inside ``out_dir``.

    Raises
    ------
    SceneError
        Naming the ``[output]`` key, for a path outside ``out_dir`` (also through a
        symbolic link), a file that another output writes too (a VTU named like a piece of
        the PVD series), an existing directory in the way, or a folder that is not writable.
    """
    check_output_names(scene, out_dir)
    root = Path(out_dir).resolve()
    for name, paths in output_paths(scene, out_dir).items():
        key = f"[output] {name}"
        for path in paths:
            where = path.resolve()
            if not where.is_relative_to(root):
                raise SceneError(key, f"{scene['output'][name]!r} leaves the output folder "
                                      f"(--out) through a symbolic link, to {where}: give a "
                                      "path inside it")
            if where.is_dir():
                raise SceneError(key, f"{where} is a directory, not a file")
        try:
            writable_dir(paths[0].parent, "its folder")
        except StoreError as err:
            raise SceneError(key, str(err)) from None
        for path in paths:  # what a killed run left; never what a running one writes
            for tmp in leftover_temporaries(path):
                tmp.unlink(missing_ok=True)




def _tolerance_info(scene, model, grad_norm):
    """What ``converged`` was judged against, each with its unit named."""
    unit, solver = force_unit(model), scene["solver"]
    return {"gtol": solver["gtol"], "gtol_unit": "k a" if solver.get("gtol_abs") is None
            else "absolute (energy / length)", "gtol_abs": gtol_abs(scene, model),
            "force_unit": unit, "grad_norm_rel": float(grad_norm) / unit}


def run_scene(scene, out_dir=None, callback=None, checkpoint=None):
    """Run a scene's protocol and write the outputs it asks for.

    Parameters
    ----------
    scene : Scene, path or mapping
        A resolved scene (:func:`~springfem.scene.schema.load_scene`), used as it is; a
        path or a plain mapping is resolved first.
    out_dir : path-like, optional
        Folder that ``[output]`` paths are relative to (created when needed). Default: the
        current directory. Nothing is written unless ``[output]`` asks for it.
    callback : callable, optional
        Passed to every :func:`springfem.relax` call (e.g. a
        :class:`springfem.runs.progress.Progress`); returning True stops that relaxation.
    checkpoint : path-like or springfem.io.checkpoint.Checkpoint, optional
        Per-step checkpoints of the hysteresis, springback and continuation protocols: a
        re-run continues from the steps saved there (ignored by the other protocols).

    Returns
    -------
    dict
        JSON-able: ``protocol``, ``energy``, ``grad_norm``, ``nit``, ``nfactor``,
        ``converged``, ``status``, ``message``, ``method``, ``backend``, ``n_nodes``,
        ``n_springs``, ``n_hinges``, ``time_s`` and ``files`` (output name -> path written,
        None for a PNG that could not be rendered), and the numbers of the protocol
        (documented in ``docs/scenes.md`` and by each protocol module's ``run``).
    """
    t0 = time.perf_counter()
    s = load_scene(scene)
    typ = s["protocol"]["type"]
    out_dir = Path.cwd() if out_dir is None else Path(out_dir)
    if any(s["output"].values()):
        check_outputs(s, out_dir)  # before the run, not after it
    run = protocol(typ).run(s, callback=callback, out_dir=out_dir, checkpoint=checkpoint)
    if run.lattice is None:  # nothing to write (the periodic cell of bulk-modulus)
        return {"protocol": typ, **run.result, "time_s": time.perf_counter() - t0, "files": {}}
    out, lat, model = run.result, run.lattice, run.model
    result = {"protocol": typ, **out, "n_nodes": int(lat.n_nodes),
              "n_springs": int(lat.n_springs), "n_hinges": int(model.n_hinges),
              **_tolerance_info(s, model, out["grad_norm"]),
              "time_s": time.perf_counter() - t0}
    view = getattr(protocol(typ), "VIEW", "oblique")
    files, errors = _write_outputs(s["output"], out_dir, lat, model, run.x, run.point_data,
                                   picture=run.picture,
                                   view=view, series=run.series,
                                   meta={**_metadata(s, result), **(run.field_data or {})})
    result["files"] = files
    if run.series is not None and "pvd" in files:
        result["series"] = files["pvd"]
    if errors:
        result["write_errors"] = errors
    return result
