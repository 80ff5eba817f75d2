"""The ``relax`` protocol: relax the scene's sheet once, with its constraints and loads."""

from springfem.protocols.base import Outcome, run_relax, summary_head

NAME = "relax"
KEYS = {}


def resolve(table):
    """The protocol takes no keys beyond ``type``."""
    return {}


def run(scene, callback=None, out_dir=None, checkpoint=None):
    """Relax the scene's start; with edge springs also ``reference_energy`` and
    ``reference_converged`` of the free sheet relaxed from flat (``nit``, ``nfev`` and the
    other counts sum every relaxation: the two of the reference and the one that follows)."""
    out, lat, model, x = run_relax(scene, callback)
    return Outcome(out, lat, model, x)


def summary(scene, result):
    """The shared opening lines."""
    return summary_head(scene, result)
