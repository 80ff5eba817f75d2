"""A protocol's counts (``nit``, ``nfactor``, ``nsolve``, ``nfev``, ``njev``, ``nhev``) are
the sums over every relaxation it ran, the edge-spring reference relaxations included."""

from pathlib import Path

import pytest

from springfem.commands.cli import main
from springfem.scene import run_scene
from springfem.solvers.result import COUNTS

ROOT = Path(__file__).resolve().parents[2]
SHEET = {"lattice": {"type": "random", "rows": 4, "cols": 4},
         "energy": {"bending": "paper", "edge_springs": 0.1}}
PUCKERED = {"lattice": {"type": "puckered", "rows": 5, "cols": 5},
            "energy": {"bending": "paper", "edge_springs": 0.1}}
SCENES = {
    "relax": {**SHEET},
    "modes": {**SHEET, "protocol": {"type": "modes"}},
    "modes-unrelaxed": {**SHEET, "protocol": {"type": "modes", "relax": False}},
    "shape": {**PUCKERED, "protocol": {"type": "shape"}},
    "flip": {**PUCKERED, "protocol": {"type": "flip"}},
    "bistability": {**PUCKERED, "protocol": {"type": "bistability", "trials": 1}},
    "hysteresis": {**SHEET, "protocol": {"type": "hysteresis", "amplitude": 0.25,
                                         "step": 0.25, "cycles": 1}},
    "springback": {**PUCKERED, "protocol": {"type": "springback", "strengths": [1e-3]}},
    "bulk-modulus": {"lattice": {"type": "equilateral", "periodic": True},
                     "protocol": {"type": "bulk-modulus", "route": "strain", "n_points": 4}},
}


def _sums(method_calls):
    return {k: sum(c["counts"][k] for c in method_calls) for k in COUNTS}


@pytest.mark.parametrize("name", list(SCENES))
def test_a_protocol_counts_every_relaxation_it_ran(method_calls, name):
    result = run_scene(SCENES[name])
    assert len(method_calls) >= 2
    sums = _sums(method_calls)
    assert {k: result[k] for k in COUNTS} == sums
    assert sums["nfev"] >= sums["njev"] >= sums["nhev"] > 0
    if name != "bulk-modulus":  # its one-node cells start at their minimum
        assert sums["nit"] > 0


def test_the_relax_example_reports_the_iterations_of_its_reference_too(method_calls, capsys):
    """Its sheet relaxed with edge springs starts at the reference's minimum and takes no
    iteration itself: the iterations reported are the reference's."""
    assert main(["run", str(ROOT / "examples" / "relax-random.toml"), "--json", "-q"]) == 0
    assert [c["counts"]["nit"] for c in method_calls][-1] == 0
    sums = _sums(method_calls)
    assert len(method_calls) == 3 and sums["nit"] > 0
    assert main(["run", str(ROOT / "examples" / "relax-random.toml")]) == 0
    out = capsys.readouterr().out
    assert f"converged after {sums['nit']} iterations" in out


def test_a_hysteresis_step_saved_before_the_counts_were_kept_counts_its_iterations():
    from springfem.protocols.hysteresis import _Step

    old = {"held_x": [[0.0, 0.0, 0.0]], "held_energy": 1.0, "held_converged": True,
           "held_nit": 4}
    step = _Step(old, "held")
    assert step.nit == 4 and dict(step) == {k: 4 if k == "nit" else 0 for k in COUNTS}
