"""Bistability survey and apex flips on relaxed flat puckered sheets."""

import numpy as np
import pytest

import springfem
from springfem.protocols import bistability as bi
from springfem.solvers.starts import relaxed_flat


@pytest.fixture(scope="module", params=[None, "paper"], ids=["springs", "paper"])
def surveyed(request):
    """A 7 x 7 puckered sheet relaxed from flat + noise, and its full interior survey."""
    lat, model, res = relaxed_flat(springfem.lattices.puckered(7, 7), bending=request.param,
                                   relax_options={"method": "flow"})
    assert res.converged
    return lat, model, res.x, bi.survey(model, res.x)


@pytest.fixture(scope="module")
def springs_sheet():
    lat, model, res = relaxed_flat(springfem.lattices.puckered(7, 7), bending=None,
                                   relax_options={"method": "flow"})
    return lat, model, res.x


def _kinds(lat, out):
    apex = lat.point_data["apex"] & out["surveyed"]
    saddle = out["surveyed"] & ~lat.point_data["apex"]
    return apex, saddle


def test_interior_rings_are_the_six_neighbours():
    lat = springfem.lattices.puckered(7, 7)
    rings = bi.interior_rings(lat)
    interior = rings[:, 0] >= 0
    assert interior.sum() == 25
    assert np.array_equal(interior, ~lat.boundary_nodes())
    edges = {tuple(e) for e in lat.edges().tolist()}
    for i in np.flatnonzero(interior):
        assert all((min(i, j), max(i, j)) in edges for j in rings[i])
        d = lat.points[rings[i]] - lat.points[i]
        ang = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        assert np.allclose(np.diff(ang), np.pi / 3)  # angular order


def test_mirror_node_reflects_through_rim_plane(springs_sheet):
    lat, _, x = springs_sheet
    nodes = np.flatnonzero(lat.point_data["apex"])
    m = bi.mirror_node(x, lat, nodes)
    y = x.copy()
    y[nodes] = m
    h0 = bi.rim_height(x, lat, nodes)
    h1 = bi.rim_height(y, lat, nodes)
    assert np.allclose(h1[nodes], -h0[nodes], atol=1e-12)
    assert np.all(np.abs(h0[nodes]) > 0.3)  # relaxed apexes stand out of their rim


def test_local_blocks_match_the_full_hessian(springs_sheet):
    lat, _, x = springs_sheet
    model = springfem.Model(lat, bending="paper")
    rings = bi.interior_rings(lat)
    group = bi._independent_sets(model, np.flatnonzero(rings[:, 0] >= 0))[0]
    assert len(group) > 1
    g, H = bi._NodeEnergy(model, group)(x)
    _, g_full, H_full = model.evaluate(x, 2)
    H_full = H_full.toarray()
    for k, i in enumerate(group):
        dofs = slice(3 * i, 3 * i + 3)
        assert np.allclose(g[k], g_full[dofs], rtol=1e-12, atol=1e-14)
        assert np.allclose(H[k], H_full[dofs, dofs], rtol=1e-12, atol=1e-14)


def test_independent_sets_share_no_element():
    lat = springfem.lattices.puckered(7, 7)
    model = springfem.Model(lat, bending="paper")
    nodes = np.flatnonzero(bi.interior_rings(lat)[:, 0] >= 0)
    groups = bi._independent_sets(model, nodes)
    assert np.array_equal(np.sort(np.concatenate(groups)), nodes)
    for grp in groups:
        for term in model.terms:
            assert np.isin(term.nodes, grp).sum(axis=1).max() <= 1


@pytest.mark.slow
def test_every_apex_bistable_no_saddle(surveyed):
    lat, _, _, out = surveyed
    apex, saddle = _kinds(lat, out)
    assert out["n_surveyed"] == 25 and apex.sum() == 8 and saddle.sum() == 17
    assert out["bistable"][apex].all()
    # True saddles (negative angular deficit) have no mirror state. The two rim nodes with a
    # small positive deficit (+0.14 rad, shallow cones) may flip on the springs-only sheet,
    # whose relaxed state is one of a continuum of zero-energy states: whether they do
    # depends on where along that valley the flat relaxation ended.
    neg = saddle & (out["angular_deficit"] < 0)
    assert (saddle & ~neg).sum() <= 2
    assert not out["bistable"][neg].any()
    assert 8 <= out["n_bistable"] <= 8 + (saddle & ~neg).sum()
    # apexes: the plain mirror start already lands on the other state; saddles: all retries
    # fall back onto the original position
    assert np.all(out["trials_used"][apex] == 0)
    assert not out["local_found"][neg].any()
    assert np.all(out["trials_used"][neg] == 30)
    assert np.all(out["local_minimum"][apex])
    assert not out["bistable"][~out["surveyed"]].any()
    assert np.isnan(out["other_energy"][~out["bistable"]]).all()


@pytest.mark.slow
def test_deficits_positive_at_apexes_smaller_at_saddles(surveyed):
    lat, _, _, out = surveyed
    apex, saddle = _kinds(lat, out)
    d = out["angular_deficit"]
    assert np.all(d[apex] > 0.6)
    assert np.all(d[saddle] < 0.3 * d[apex].min())
    # most saddles are negative (measured: 15 of 17; two rim nodes have about +0.14)
    assert (d[saddle] < 0).sum() >= 15
    assert np.isnan(d[lat.boundary_nodes()]).all()


@pytest.mark.slow
def test_other_state_is_the_mirror_image(surveyed):
    lat, _, x, out = surveyed
    apex, _ = _kinds(lat, out)
    nodes = np.flatnonzero(apex)
    y = x.copy()
    y[nodes] = out["other_position"][nodes]
    h0 = bi.rim_height(x, lat, nodes)[nodes]
    h1 = bi.rim_height(y, lat, nodes, frame=x)[nodes]
    assert np.all(np.sign(h1) == -np.sign(h0))
    assert np.all((np.abs(h1) > 0.8 * np.abs(h0)) & (np.abs(h1) < 1.25 * np.abs(h0)))
    assert np.all(out["displacement"][nodes] > 0.8 * lat.a)


@pytest.mark.slow
def test_other_state_energy_close_to_original(surveyed):
    lat, model, _, out = surveyed
    apex, _ = _kinds(lat, out)
    E0, E1 = out["energy"], out["other_energy"][apex]
    if model.bending is None:  # springs only: both states are zero-energy configurations
        assert E0 < 1e-15 and np.all(E1 < 1e-15)
    else:
        assert np.all(np.abs(E1 - E0) < 0.03 * E0)


@pytest.mark.slow
def test_survey_is_deterministic_and_node_local(springs_sheet):
    lat, model, x = springs_sheet
    nodes = [16, 25, 29, 39]  # two saddles (random retries), two apexes
    a = bi.survey(model, x, nodes, seed=3)
    b = bi.survey(model, x, nodes, seed=3)
    full = bi.survey(model, x, seed=3)
    for key in ("bistable", "other_energy", "other_position", "local_position", "trials_used"):
        assert np.array_equal(a[key], b[key], equal_nan=True)
        assert np.array_equal(a[key][nodes], full[key][nodes], equal_nan=True)
    assert a["surveyed"].sum() == 4


def test_survey_rejects_boundary_nodes(springs_sheet):
    _, model, x = springs_sheet
    with pytest.raises(ValueError, match="not interior"):
        bi.survey(model, x, [0])


def test_kicks_seeded_and_inside_ball():
    k1 = bi._kicks(0, 5, 30, 0.3, 1.0)
    assert np.array_equal(k1, bi._kicks(0, 5, 30, 0.3, 1.0))
    assert not np.array_equal(k1, bi._kicks(1, 5, 30, 0.3, 1.0))
    r = np.linalg.norm(k1, axis=1)
    assert r.max() <= 0.3 and r.min() > 0


@pytest.mark.slow
def test_flip_apex_changes_mean_curvature_not_deficit():
    lat, model, res = relaxed_flat(springfem.lattices.puckered(7, 7), bending="paper",
                                   relax_options={"method": "flow"})
    out = bi.flip(model, res.x, 25)
    assert out["flipped"] and out["converged"]
    assert abs(out["energy_after"] - out["energy_before"]) < 0.03 * out["energy_before"]
    assert out["moved_most"][0] == 25
    assert out["displacement"][25] > 0.8
    # the deficit is intrinsic (spring lengths), so mirroring one pyramid barely changes it,
    # while the mean curvature at the apex changes sign
    assert abs(out["total_deficit_change"]) < 1e-2
    assert np.sign(out["mean_curvature_after"][25]) == -np.sign(out["mean_curvature_before"][25])
    assert out["mean_curvature_change_total"] > 1.0
    # a saddle node does not flip: the sheet relaxes back, to within what the stopping tests
    # (gtol = 1e-10 at both ends) allow along the softest non-rigid mode:
    # |dx| <= 2 sqrt(3N) gtol / lambda_7
    back = bi.flip(model, res.x, 15)
    lam = np.linalg.eigvalsh(model.hessian(res.x).toarray())[6]
    assert not back["flipped"] and back["rmsd"] < 2 * np.sqrt(3 * lat.n_nodes) * 1e-10 / lam


@pytest.mark.parametrize("kw", [{"flip_tol": -0.1}, {"kick": np.nan}, {"trials": -1},
                                {"trials": 2.5}])
def test_survey_rejects_bad_parameters(springs_sheet, kw):
    _, model, x = springs_sheet
    with pytest.raises(ValueError):
        bi.survey(model, x, [25], **kw)
