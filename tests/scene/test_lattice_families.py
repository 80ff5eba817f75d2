"""The proposed lattice families as scenes declare them."""

import numpy as np
import pytest

from springfem import lattices
from springfem.protocols.base import build_lattice
from springfem.scene import SceneError, load_scene


def test_a_hierarchical_scene_builds_the_python_lattice():
    scene = load_scene({"lattice": {"type": "hierarchical", "rows": 10, "cols": 11,
                                    "levels": 2, "ratio": 2.5, "amplitudes": [0.5, 2.0],
                                    "base": "random", "pattern": "random", "seed": 4},
                        "energy": {"k": 2.0}})
    lat = build_lattice(scene)
    ref = lattices.hierarchical(10, 11, 2, 2.5, [0.5, 2.0], base="random", pattern="random",
                                seed=4)
    np.testing.assert_array_equal(lat.rest_length, ref.rest_length)
    np.testing.assert_array_equal(lat.stiffness, 2.0 * ref.stiffness)


def test_hierarchical_defaults_are_the_builders():
    lat = build_lattice(load_scene({"lattice": {"type": "hierarchical", "size": 9}}))
    np.testing.assert_array_equal(lat.rest_length, lattices.hierarchical(9, 9).rest_length)


@pytest.mark.parametrize("keys, key", [
    ({"levels": -1}, "levels"), ({"ratio": 1}, "ratio"), ({"amplitudes": [1.0]}, "amplitudes"),
    ({"amplitudes": [1.0, -2.0]}, "amplitudes[1]"), ({"base": "hexagons"}, "base"),
    ({"pattern": "stripes"}, "pattern"),
])
def test_bad_hierarchical_keys_are_named(keys, key):
    with pytest.raises(SceneError) as err:
        load_scene({"lattice": {"type": "hierarchical", **keys}})
    assert f"[lattice] {key}" in str(err.value)


def test_hierarchical_keys_belong_to_hierarchical_lattices():
    with pytest.raises(SceneError, match="applies only to type 'hierarchical'"):
        load_scene({"lattice": {"type": "puckered", "ratio": 3}})
