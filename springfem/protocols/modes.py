"""The ``modes`` protocol: the floppy modes and states of self-stress of the relaxed free sheet,
and with ``k >= 1`` its k lowest modes (free or constrained) with eigenvalues and frequencies."""

import numpy as np

from springfem.analysis.eigenmodes import MASSES, eigenmodes
from springfem.analysis.modes import floppiness_by_class, floppy_modes, self_stress_count
from springfem.energy.problem import Problem
from springfem.protocols.base import (
    Outcome,
    build_parts,
    constraints,
    gtol_abs,
    run_relax,
    sum_counts,
    summary_head,
)
from springfem.protocols.checks import SceneError, boolean, choice, integer, number, positive
from springfem.solvers.modal import MODAL_METHODS

NAME = "modes"
KEYS = {"relax": True, "rel_tol": 1e-8, "write_modes": False, "max_modes": 10,
        "rigid": "remove", "k": 0, "masses": "none", "density": 1.0, "sigma": "auto",
        "eigensolver": "auto", "animate": 0, "animate_amplitude": 0.2, "animate_frames": 24}
SERIES = True  # with k >= 1: one mode animated over a period

#: Digits of the VTU names of the k lowest modes: ``mode_000``, ``mode_001``, ...
MODE_DIGITS = 3


def _sigma(where, v):
    if v == "auto":
        return v
    return number(where, v, None, 'a finite number or "auto"')


def resolve(t):
    """``relax`` first or not, ``rel_tol`` of the zero modes, ``write_modes``, ``max_modes``,
    ``rigid`` (the floppiness reading, and whether the k lowest modes keep the rigid motions),
    and for the k lowest modes ``k``, ``masses``, ``density``, ``sigma``, ``eigensolver``,
    ``animate``, ``animate_amplitude``, ``animate_frames``."""
    w = "[protocol]"
    get = lambda key: t.get(key, KEYS[key])  # noqa: E731
    return {"relax": boolean(f"{w} relax", get("relax")),
            "rel_tol": number(f"{w} rel_tol", get("rel_tol"), lambda x: 0 < x < 1,
                              "a number in (0, 1)"),
            "write_modes": boolean(f"{w} write_modes", get("write_modes")),
            "max_modes": integer(f"{w} max_modes", get("max_modes"), 0),
            "rigid": choice(f"{w} rigid", get("rigid"), ("remove", "include")),
            "k": integer(f"{w} k", get("k"), 0),
            "masses": choice(f"{w} masses", get("masses"), ("none", *MASSES)),
            "density": positive(f"{w} density", get("density")),
            "sigma": _sigma(f"{w} sigma", get("sigma")),
            "eigensolver": choice(f"{w} eigensolver", get("eigensolver"), MODAL_METHODS),
            "animate": integer(f"{w} animate", get("animate"), 0),
            "animate_amplitude": positive(f"{w} animate_amplitude", get("animate_amplitude")),
            "animate_frames": integer(f"{w} animate_frames", get("animate_frames"), 2)}


def _unknowns(cons, n_nodes):
    """Unknowns left by the ``[constraints]`` table."""
    held = 3 * (len(cons["fixed"]) + len(cons["prescribed"]))
    return 3 * n_nodes - held - 2 * len(cons["lines"]) - len(cons["planes"])


def check(scene, n_nodes):
    """Without ``k``, the free sheet: no constraints; ``k`` within the unknowns; the PVD
    animates one of the k modes."""
    p, cons = scene["protocol"], scene["constraints"]
    if any(cons.values()) and p["k"] == 0:
        raise SceneError("[constraints]", "protocol 'modes' analyses the floppy modes of the "
                                          "free sheet and takes no constraints (loads are "
                                          "allowed), unless [protocol] k >= 1 asks for the k "
                                          "lowest modes, which may be constrained")
    n = _unknowns(cons, n_nodes) - (6 if p["rigid"] == "remove" else 0)
    if p["k"] > n:
        raise SceneError("[protocol] k", f"expected at most {max(n, 0)} modes ({n_nodes} "
                                         f"nodes, their constraints and, with rigid = "
                                         f"'remove', up to 6 rigid motions), got {p['k']}")
    if scene["output"]["pvd"] is not None:
        if p["k"] == 0:
            raise SceneError("[output] pvd", "protocol 'modes' writes a PVD series (one mode "
                                             "animated) only with [protocol] k >= 1")
        if p["animate"] >= p["k"]:
            raise SceneError("[protocol] animate", f"expected a mode index below k = "
                                                   f"{p['k']}, got {p['animate']}")


def _unrelaxed(scene, callback):
    """The summary of the start itself (``[protocol] relax = false``)."""
    lat, model, cons, x, reference = build_parts(scene, callback)
    if cons is not None:
        x = Problem(model, x, cons).x_base  # prescribed nodes where they are held
    energy, g = model.evaluate(x, 1)[:2]
    grad_norm = float(np.max(np.abs(g))) if len(g) else 0.0
    converged = grad_norm <= gtol_abs(scene, model)
    out = {"energy": float(energy), "grad_norm": grad_norm,
           **sum_counts(*[r for r in (reference,) if r is not None]),
           "converged": converged, "status": 0 if converged else 1,
           "message": "not relaxed ([protocol] relax = false)", "method": "none",
           "backend": None}
    return out, lat, model, x


def _floppy(p, lat, model, x):
    """The free sheet's floppy-mode numbers and VTU arrays."""
    r = floppy_modes(model, x, rel_tol=p["rel_tol"])
    n_ss = self_stress_count(lat, x, rel_tol=p["rel_tol"])
    out = dict(n_zero=r.n_zero, n_negative=r.n_negative, n_rigid=r.n_rigid,
               n_floppy=r.n_floppy, n_self_stress=n_ss, gap=r.gap, threshold=r.threshold,
               lambda_max=r.lambda_max, maxwell_floppy=3 * lat.n_nodes - lat.n_springs - 6 + n_ss,
               modes_method=r.method, floppiness_by_class=floppiness_by_class(
                   r.reading(p["rigid"]), lat))
    point_data = {"floppiness": r.reading(p["rigid"]), "floppiness_floppy": r.floppiness,
                  "floppiness_null": r.floppiness_null}
    if p["write_modes"]:
        for j in range(min(r.n_floppy, p["max_modes"])):
            point_data[f"mode_{j}"] = r.modes[:, j].reshape(-1, 3)
    return out, point_data


def mode_name(j):
    """VTU name of mode j of the k lowest: ``mode_000``, ``mode_001``, ..."""
    return f"mode_{j:0{MODE_DIGITS}d}"


def _lowest(p, model, x, cons):
    """The k lowest modes: JSON numbers, VTU point arrays, VTU field data, the result."""
    r = eigenmodes(model, x, p["k"], constraints=cons, rigid=p["rigid"],
                   masses=None if p["masses"] == "none" else p["masses"], density=p["density"],
                   method=p["eigensolver"], sigma=None if p["sigma"] == "auto" else p["sigma"],
                   rel_tol=p["rel_tol"])
    freq = None if r.frequencies is None else r.frequencies.tolist()
    out = {"eigenvalues": r.eigenvalues.tolist(), "frequencies": freq,
           "spectrum": {**r.summary(), "residuals": r.residuals.tolist()}}
    point_data = {mode_name(j): r.modes[j] for j in range(r.k)}
    field = {"eigenvalues": r.eigenvalues.tolist(), "spectrum_n_rigid": r.n_rigid,
             "spectrum_n_floppy": r.n_floppy, "spectrum_gap": r.gap,
             "spectrum_threshold": r.threshold}
    field.update({f"eigenvalue_{j:0{MODE_DIGITS}d}": float(w) for j, w in enumerate(r.eigenvalues)})
    if freq is not None:
        field["frequencies"] = freq
        field.update({f"frequency_{j:0{MODE_DIGITS}d}": f for j, f in enumerate(freq)})
    return out, point_data, field, r


def _animation(p, lat, x, r, path):
    """The PVD series of mode ``animate``: one period, largest node displacement
    ``animate_amplitude * a``; frame times are the phase, in periods."""
    v = r.modes[p["animate"]]
    v = v / max(float(np.max(np.linalg.norm(v, axis=1))), np.finfo(float).tiny)
    n = p["animate_frames"]
    times = [j / n for j in range(n)]
    amp = p["animate_amplitude"] * lat.a
    frames = [{"x": x + amp * np.sin(2 * np.pi * t) * v, "point_data": {"mode": v}}
              for t in times]
    return {"path": path, "frames": frames, "times": times, "reference": x}


def run(scene, callback=None, out_dir=None, checkpoint=None):
    """``relaxed``, ``rigid``; for the free sheet ``n_zero``, ``n_negative``, ``n_rigid``,
    ``n_floppy``, ``n_self_stress``, ``gap``, ``threshold``, ``lambda_max``,
    ``maxwell_floppy``, ``modes_method`` and ``floppiness_by_class``
    (:func:`springfem.analysis.modes.floppiness_by_class` of the reading ``rigid`` asks for),
    the VTU carrying ``floppiness`` (that reading), ``floppiness_floppy``,
    ``floppiness_null`` and, with ``write_modes``, ``mode_0``, ...; with ``k >= 1`` also
    ``eigenvalues``, ``frequencies`` and ``spectrum``
    (:meth:`springfem.analysis.eigenmodes.ModesResult.summary` and the residuals), the VTU
    carrying ``mode_000``, ... and the eigenvalues as field data, and ``[output] pvd`` one
    mode animated. The VTU field data holds the counts too: ``n_zero``, ``n_rigid``,
    ``n_floppy``, ``gap`` (free sheet) and ``spectrum_n_rigid``, ``spectrum_n_floppy``,
    ``spectrum_gap``, ``spectrum_threshold`` (k lowest)."""
    p = scene["protocol"]
    out, lat, model, x = (run_relax if p["relax"] else _unrelaxed)(scene, callback)
    cons = constraints(scene)
    out.update(relaxed=p["relax"], rigid=p["rigid"])
    point_data, field, series = {}, None, None
    if cons is None:
        floppy, point_data = _floppy(p, lat, model, x)
        out.update(floppy)
        field = {key: floppy[key] for key in ("n_zero", "n_rigid", "n_floppy", "gap")}
    if p["k"] > 0:
        lowest, arrays, more, r = _lowest(p, model, x, cons)
        out.update(lowest)
        point_data.update(arrays)
        field = {**(field or {}), **more}
        pvd = scene["output"]["pvd"]
        if pvd is not None:
            series = _animation(p, lat, x, r, out_dir / pvd)
    return Outcome(out, lat, model, x, point_data, series=series, field_data=field)


def summary(scene, result):
    """The shared lines, then the count of modes and the lowest eigenvalues."""
    lines = summary_head(scene, result)
    if "n_zero" in result:
        lines.append(f"modes     {result['n_zero']} zero ({result['n_rigid']} rigid, "
                     f"{result['n_floppy']} floppy), {result['n_negative']} negative, "
                     f"{result['n_self_stress']} states of self-stress, gap {result['gap']}")
    if "spectrum" in result:
        s = result["spectrum"]
        w = ", ".join(f"{v:.4e}" for v in result["eigenvalues"][:6])
        more = ", ..." if s["k"] > 6 else ""
        lines.append(f"lowest    {s['k']} modes ({s['method']}, rigid {s['rigid']}: "
                     f"{s['n_rigid']} rigid, {s['n_floppy']} floppy), eigenvalues [{w}{more}] "
                     f"{s['eigenvalue_unit']}, gap {s['gap']}")
    return lines
