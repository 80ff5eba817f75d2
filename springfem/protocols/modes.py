"""The ``modes`` protocol: the floppy modes and states of self-stress of the relaxed free sheet."""

import numpy as np

from springfem.analysis.modes import floppiness_by_class, floppy_modes, self_stress_count
from springfem.protocols.base import (
    Outcome,
    build_parts,
    gtol_abs,
    run_relax,
    sum_counts,
    summary_head,
)
from springfem.protocols.checks import SceneError, boolean, choice, integer, number

NAME = "modes"
KEYS = {"relax": True, "rel_tol": 1e-8, "write_modes": False, "max_modes": 10,
        "rigid": "remove"}


def resolve(t):
    """``relax`` first or not, ``rel_tol`` of the zero modes, ``write_modes``, ``max_modes``,
    ``rigid`` (the floppiness reading)."""
    where = "[protocol]"
    return {"relax": boolean(f"{where} relax", t.get("relax", KEYS["relax"])),
            "rel_tol": number(f"{where} rel_tol", t.get("rel_tol", KEYS["rel_tol"]),
                              lambda x: 0 < x < 1, "a number in (0, 1)"),
            "write_modes": boolean(f"{where} write_modes",
                                   t.get("write_modes", KEYS["write_modes"])),
            "max_modes": integer(f"{where} max_modes", t.get("max_modes", KEYS["max_modes"]), 0),
            "rigid": choice(f"{where} rigid", t.get("rigid", KEYS["rigid"]),
                            ("remove", "include"))}


def check(scene, n_nodes):
    """The free sheet: no constraints."""
    if any(scene["constraints"].values()):
        raise SceneError("[constraints]", "protocol 'modes' analyses the free sheet and takes "
                                          "no constraints (loads are allowed)")


def _unrelaxed(scene, callback):
    """The summary of the start itself (``[protocol] relax = false``)."""
    lat, model, _, x, reference = build_parts(scene, callback)
    energy, g = model.evaluate(x, 1)[:2]
    grad_norm = float(np.max(np.abs(g))) if len(g) else 0.0
    converged = grad_norm <= gtol_abs(scene, model)
    out = {"energy": float(energy), "grad_norm": grad_norm,
           **sum_counts(*[r for r in (reference,) if r is not None]),
           "converged": converged, "status": 0 if converged else 1,
           "message": "not relaxed ([protocol] relax = false)", "method": "none",
           "backend": None}
    return out, lat, model, x


def run(scene, callback=None, out_dir=None, checkpoint=None):
    """``relaxed``, ``n_zero``, ``n_negative``, ``n_rigid``, ``n_floppy``, ``n_self_stress``,
    ``gap``, ``threshold``, ``lambda_max``, ``maxwell_floppy``, ``modes_method``, ``rigid``
    and ``floppiness_by_class`` (:func:`springfem.analysis.modes.floppiness_by_class` of the reading
    ``rigid`` asks for); the VTU carries ``floppiness`` (that reading),
    ``floppiness_floppy``, ``floppiness_null`` and, with ``write_modes``, ``mode_0``, ..."""
    p = scene["protocol"]
    out, lat, model, x = (run_relax if p["relax"] else _unrelaxed)(scene, callback)
    r = floppy_modes(model, x, rel_tol=p["rel_tol"])
    n_ss = self_stress_count(lat, x, rel_tol=p["rel_tol"])
    out.update(relaxed=p["relax"], n_zero=r.n_zero, n_negative=r.n_negative,
               n_rigid=r.n_rigid, n_floppy=r.n_floppy, n_self_stress=n_ss, gap=r.gap,
               threshold=r.threshold, lambda_max=r.lambda_max,
               maxwell_floppy=3 * lat.n_nodes - lat.n_springs - 6 + n_ss,
               modes_method=r.method, rigid=p["rigid"],
               floppiness_by_class=floppiness_by_class(r.reading(p["rigid"]), lat))
    point_data = {"floppiness": r.reading(p["rigid"]), "floppiness_floppy": r.floppiness,
                  "floppiness_null": r.floppiness_null}
    if p["write_modes"]:
        for j in range(min(r.n_floppy, p["max_modes"])):
            point_data[f"mode_{j}"] = r.modes[:, j].reshape(-1, 3)
    return Outcome(out, lat, model, x, point_data)


def summary(scene, result):
    """The shared lines, then the count of modes."""
    return [*summary_head(scene, result),
            f"modes     {result['n_zero']} zero ({result['n_rigid']} rigid, "
            f"{result['n_floppy']} floppy), {result['n_negative']} negative, "
            f"{result['n_self_stress']} states of self-stress, gap {result['gap']}"]
