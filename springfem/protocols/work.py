"""How much work a protocol's keys ask for: its steps and the states it keeps, before a run.

A protocol module may declare ``work(p, n_nodes) -> Work`` (``p`` its resolved
``[protocol]`` table); a protocol without one runs a few relaxations (:data:`FEW`;
:func:`springfem.protocols.registry.protocol_work` looks it up). The scene refuses a
protocol of more than :data:`MAX_STEPS` steps (:func:`check_steps`, when the scene is
resolved), and the memory check of a run (:func:`springfem.runs.memory.check_scene`) adds
the states it keeps to the memory of relaxing the sheet.

Examples
--------
>>> from springfem.protocols import hysteresis
>>> w = hysteresis.work({"amplitude": 3.0, "step": 0.25, "cycles": 4}, 100)
>>> w.steps, w.states, w.keys
(193, 772, '[protocol] amplitude, step, cycles')
"""

from __future__ import annotations

from dataclasses import dataclass

from springfem.errors import SceneError

__all__ = ["Work", "MAX_STEPS", "FEW", "check_steps", "count"]

#: The most steps a protocol may take (imposed heights, points of a path, kicks, strengths):
#: a million is far beyond any study (the study's hysteresis has 193 imposed heights), so
#: more is taken for a mistyped parameter.
MAX_STEPS = 10**6


@dataclass(frozen=True)
class Work:
    """The work a protocol's keys ask for.

    Attributes
    ----------
    steps : float
        Steps of the protocol, each one or a few relaxations (inf when it overflows).
    states : float
        Arrays of node positions, (N, 3) floats, the run keeps at once.
    keys : str
        The keys that set them, as shown: ``"[protocol] amplitude, step, cycles"``.
    how : str
        How the steps follow from the keys, e.g. ``"4 x cycles x amplitude / step = 193
        imposed heights (two relaxations each)"``.
    fewer : str
        How to ask for fewer steps (ends the message of a refusal); may be empty.
    """

    steps: float
    states: float
    keys: str
    how: str
    fewer: str = ""


#: The work of a protocol without a ``work`` function: a few relaxations and states.
FEW = Work(steps=1, states=3, keys="[protocol] type", how="a few relaxations")


def check_steps(work):
    """SceneError naming the keys of a :class:`Work` of more than MAX_STEPS steps."""
    if not work.steps <= MAX_STEPS:  # inf and NaN too
        fewer = f": {work.fewer}" if work.fewer else ""
        raise SceneError(work.keys, f"{work.how}, more than the {MAX_STEPS} steps a run may "
                                    f"take{fewer}")


def count(x):
    """A count for a message: an integer up to 10^6, else 3 significant digits."""
    return f"{int(x)}" if x <= 10**6 and x == int(x) else f"{x:.3g}"
