"""Tests for springfem.io: VTU read back by VTK itself, PVD series, PNG snapshots."""

import math
import os
import sys
import warnings
from pathlib import Path
from xml.etree import ElementTree as ET

import meshio
import numpy as np
import pytest

from springfem import io, lattices

pv = pytest.importorskip("pyvista")


def random_sheet(rows=4, cols=4, seed=0):
    """A random sheet with boundary edge springs (two spring kinds) and uneven stiffness."""
    lat = lattices.with_edge_springs(lattices.random(rows, cols, spread=0.1, seed=seed))
    lat.stiffness = np.random.default_rng(seed).uniform(0.5, 2.0, lat.n_springs)
    return lat


@pytest.fixture
def sheet():
    return random_sheet()


@pytest.fixture
def state(sheet):
    """A non-trivial configuration and gradient on the sheet."""
    rng = np.random.default_rng(1)
    x = sheet.points * [1.05, 0.97, 1.0] + rng.normal(0.0, 0.05, sheet.points.shape)
    g = rng.normal(size=3 * sheet.n_nodes)  # flat on purpose
    return x, g


def reference_spring_values(lat, x):
    """Strain and energy by a plain loop, independent of springfem.io's vectorised code."""
    strain, energy = [], []
    for (i, j), l0, k in zip(lat.springs, lat.rest_length, lat.stiffness):
        L = math.dist(x[i], x[j])
        strain.append((L - l0) / l0)
        energy.append(0.5 * k * (L - l0) ** 2)
    return np.array(strain), np.array(energy)


def _vtk_multiblock(vtm):
    import vtk

    reader = vtk.vtkXMLMultiBlockDataReader()
    reader.SetFileName(str(vtm))
    reader.Update()
    return reader.GetOutput()


def _vtk_blocks(vtm):
    """The blocks of a .vtm through VTK's own multiblock reader: name -> pyvista grid."""
    import vtk

    mb = _vtk_multiblock(vtm)
    names = [mb.GetMetaData(j).Get(vtk.vtkCompositeDataSet.NAME())
             for j in range(mb.GetNumberOfBlocks())]
    return {name: pv.wrap(mb.GetBlock(j)) for j, name in enumerate(names)}


def _vtk_field_data(grid):
    """Field data of a VTK grid: name -> str (string arrays) or numpy array."""
    fd = grid.GetFieldData()
    out = {}
    for j in range(fd.GetNumberOfArrays()):
        arr = fd.GetAbstractArray(j)
        if arr.IsA("vtkStringArray"):
            out[arr.GetName()] = arr.GetValue(0)
        else:
            out[arr.GetName()] = np.array([arr.GetTuple1(i)
                                           for i in range(arr.GetNumberOfTuples())])
    return out


def test_vtu_read_back_by_vtk(tmp_path, sheet, state):
    """Surface and springs are separate blocks: every array covers exactly its own cells,
    nothing is NaN-padded; VTK's multiblock reader sees both, with the field data."""
    x, g = state
    T, S = sheet.n_triangles, sheet.n_springs
    sheet.point_data["tag"] = np.arange(sheet.n_nodes, dtype=float)
    sheet.point_data["pinned"] = sheet.point_data["row"] == 0
    n = sheet.n_nodes
    extra_pd = {"temperature": np.linspace(0, 1, n), "pair": np.ones((n, 2))}
    extra_cd = {"damage": np.linspace(0, 1, S), "area_ratio": np.linspace(1, 2, T)}
    meta = {"energy": 1.25, "converged": True, "nit": 7, "scene": '[lattice]\ntype = "x"\n'}
    path = io.write_vtu(
        tmp_path / "sub" / "dir" / "sheet.vtu",
        sheet,
        x,
        gradient=g,
        point_data=extra_pd,
        cell_data=extra_cd,
        field_data=meta,
    )
    assert path == tmp_path / "sub" / "dir" / "sheet.vtu" and path.is_file()
    assert sorted(p.name for p in path.parent.iterdir()) == [
        "sheet.vtm", "sheet.vtu", "sheet_springs.vtu"]

    blocks = _vtk_blocks(path.with_suffix(".vtm"))
    assert list(blocks) == ["surface", "springs"]
    surface, springs = blocks["surface"], blocks["springs"]
    for grid in (surface, springs):
        np.testing.assert_array_equal(grid.points, x)
    assert surface.n_cells == T and set(surface.celltypes) == {pv.CellType.TRIANGLE}
    assert springs.n_cells == S and set(springs.celltypes) == {pv.CellType.LINE}
    np.testing.assert_array_equal(surface.cells_dict[pv.CellType.TRIANGLE], sheet.triangles)
    np.testing.assert_array_equal(springs.cells_dict[pv.CellType.LINE], sheet.springs)

    expected_points = {
        "displacement": x - sheet.points,
        "height": x[:, 2],
        "force": -g.reshape(-1, 3),
        **{k: v for k, v in sheet.point_data.items() if k != "pinned"},
        "pinned:bool": sheet.point_data["pinned"].astype(np.uint8),  # VTU has no bool
        **extra_pd,
    }
    assert set(surface.point_data.keys()) == set(expected_points)
    for name, want in expected_points.items():
        np.testing.assert_array_equal(surface.point_data[name], want, err_msg=name)

    strain, energy = reference_spring_values(sheet, x)
    p0, p1, p2 = (x[sheet.triangles[:, k]] for k in range(3))
    cross = np.cross(p1 - p0, p2 - p0)
    normal = cross / np.linalg.norm(cross, axis=1, keepdims=True)
    on_springs = {"rest_length": sheet.rest_length, "stiffness": sheet.stiffness,
                  "strain": strain, "spring_energy": energy, "damage": extra_cd["damage"]}
    on_surface = {"normal": normal, "area_ratio": extra_cd["area_ratio"]}
    assert set(springs.cell_data.keys()) == set(on_springs) | {"spring_kind"}
    assert set(surface.cell_data.keys()) == set(on_surface)
    for grid, want in ((springs, on_springs), (surface, on_surface)):
        for name, values in want.items():
            assert np.isfinite(grid.cell_data[name]).all(), name  # no padding
            np.testing.assert_allclose(grid.cell_data[name], values, rtol=1e-12, atol=1e-14,
                                       err_msg=name)
    kind = springs.cell_data["spring_kind"]
    assert kind.dtype == np.int8
    np.testing.assert_array_equal(kind, sheet.spring_kind)
    for grid in (surface, springs):  # numbers in every file (meshio reads the VTU files)
        fd = _vtk_field_data(grid)
        assert fd["energy"].tolist() == [1.25] and fd["nit"].tolist() == [7]
        assert fd["converged"].tolist() == [1] and "scene" not in fd
    assert _vtk_field_data(_vtk_multiblock(path.with_suffix(".vtm")))["scene"] == meta["scene"]
    assert io.read_field_data(path.with_suffix(".vtm")) == {
        "energy": 1.25, "converged": 1, "nit": 7, "scene": meta["scene"],
        "lattice_a": sheet.a}  # and the spacing, which springfem writes itself
    assert meshio.read(path).field_data["energy"].tolist() == [1.25]


def test_a_failed_write_leaves_the_previous_files(tmp_path, sheet, state, monkeypatch):
    """Atomic snapshots: a write that fails half-way (a full disk) keeps the old files whole
    and leaves no temporary behind."""
    x, _ = state
    path = io.write_vtu(tmp_path / "s.vtu", sheet)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def full_disk(filename, mesh, **kwargs):
        Path(filename).write_bytes(b"<VTKFile half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(meshio, "write", full_disk)
    with pytest.raises(OSError, match="No space"):
        io.write_vtu(path, sheet, x)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_strain_and_energy_against_loop(sheet, state):
    x, _ = state
    strain, energy = io.spring_strain_energy(x, sheet.springs, sheet.rest_length, sheet.stiffness)
    want_strain, want_energy = reference_spring_values(sheet, x)
    np.testing.assert_allclose(strain, want_strain, rtol=1e-12)
    np.testing.assert_allclose(energy, want_energy, rtol=1e-12)
    assert np.ptp(strain) > 0.01  # the configuration really is strained, unevenly
    # closed form: a unit equilateral sheet stretched uniformly by 1.2 (rest length 1)
    flat = lattices.equilateral(3, 4, a=1.0)
    s1, e1 = io.spring_strain_energy(
        1.2 * flat.points, flat.springs, flat.rest_length, np.full(flat.n_springs, 3.0)
    )
    np.testing.assert_allclose(s1, 0.2, rtol=1e-12)
    np.testing.assert_allclose(e1, 0.5 * 3.0 * 0.2**2, rtol=1e-12)


def test_triangle_normals_are_unit_and_orthogonal(sheet, state):
    x, _ = state
    n = io.triangle_normals(x, sheet.triangles)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, rtol=1e-12)
    for a, b in [(0, 1), (1, 2)]:
        edge = x[sheet.triangles[:, b]] - x[sheet.triangles[:, a]]
        np.testing.assert_allclose(np.einsum("ij,ij->i", n, edge), 0.0, atol=1e-12)
    # flat sheet: normals are +-z
    flat = io.triangle_normals(sheet.points, sheet.triangles)
    np.testing.assert_allclose(np.abs(flat[:, 2]), 1.0)


def test_displacement_only_when_deformed(tmp_path, sheet, state):
    x, _ = state
    ref = sheet.points + 0.5
    assert "displacement" not in pv.read(io.write_vtu(tmp_path / "a.vtu", sheet)).point_data
    assert (
        "displacement"
        not in pv.read(io.write_vtu(tmp_path / "b.vtu", sheet, sheet.points)).point_data
    )
    grid = pv.read(io.write_vtu(tmp_path / "c.vtu", sheet, x.ravel(), reference=ref))
    np.testing.assert_allclose(grid.point_data["displacement"], x - ref)
    assert "force" not in grid.point_data


def test_read_vtu_round_trip(tmp_path, sheet, state):
    x, g = state
    sheet.point_data["pinned"] = sheet.point_data["col"] == 0
    temperature = np.arange(sheet.n_nodes, dtype=float)
    path = io.write_vtu(
        tmp_path / "rt.vtu", sheet, x, gradient=g, point_data={"temperature": temperature}
    )
    lat, x_read, point_data = io.read_vtu(path)
    np.testing.assert_array_equal(x_read, x)
    np.testing.assert_array_equal(lat.springs, sheet.springs)
    np.testing.assert_array_equal(lat.triangles, sheet.triangles)
    np.testing.assert_array_equal(lat.rest_length, sheet.rest_length)
    np.testing.assert_array_equal(lat.stiffness, sheet.stiffness)
    np.testing.assert_array_equal(lat.spring_kind, sheet.spring_kind)
    assert set(np.unique(lat.spring_kind)) == {0, 1}  # both kinds survive the trip
    np.testing.assert_allclose(lat.points, sheet.points, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(point_data["force"], -g.reshape(-1, 3))
    assert set(lat.point_data) == {"row", "col", "pinned", "temperature"}
    assert lat.point_data["pinned"].dtype == bool
    np.testing.assert_array_equal(lat.point_data["pinned"], sheet.point_data["pinned"])
    np.testing.assert_array_equal(lat.point_data["temperature"], temperature)


def test_series_streams_a_generator_and_pvd_reads(tmp_path, sheet):
    n_frames, times = 4, [0.0, 0.25, 0.5, 1.5]

    def frames():
        for k in range(n_frames):
            if k:  # the previous frame is on disk before the next is asked for
                assert (tmp_path / f"run_{k - 1:04d}.vtu").is_file()
            yield sheet.points + [0.0, 0.0, 0.1 * k]

    path = io.write_series(tmp_path / "run.pvd", sheet, frames(), times=times)
    pieces = [name for k in range(n_frames) for name in (f"run_{k:04d}.vtu",
                                                           f"run_{k:04d}_springs.vtu")]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.pvd"] + pieces
    files = [d.get("file") for d in ET.parse(path).getroot().iter("DataSet")]
    assert files == pieces  # relative names, surface (part 0) then springs (part 1)
    assert [p.name for p in io.series_files(path)] == ["run.pvd"] + pieces

    reader = pv.get_reader(path)
    assert reader.number_time_points == n_frames
    np.testing.assert_allclose(reader.time_values, times)
    reader.set_active_time_value(1.5)
    surface, springs = reader.read()  # the two parts of one time step
    np.testing.assert_allclose(surface.point_data["height"], 0.3)
    assert surface.n_cells == sheet.n_triangles and springs.n_cells == sheet.n_springs
    assert np.isfinite(springs.cell_data["strain"]).all()


def test_series_dict_frames_and_default_times(tmp_path, sheet, state):
    x, g = state
    frames = [{"x": sheet.points}, {"x": x, "gradient": g}, x]
    path = io.write_series(
        tmp_path / "out" / "dict.pvd", sheet, frames, point_data={"mark": np.ones(sheet.n_nodes)}
    )
    reader = pv.get_reader(path)
    np.testing.assert_allclose(reader.time_values, [0.0, 1.0, 2.0])
    second = pv.read(tmp_path / "out" / "dict_0001.vtu")
    np.testing.assert_array_equal(second.point_data["force"], -g.reshape(-1, 3))
    np.testing.assert_array_equal(second.point_data["mark"], 1.0)


def test_series_errors(tmp_path, sheet):
    frames = [sheet.points, sheet.points]
    with pytest.raises(ValueError, match=".pvd"):
        io.write_series(tmp_path / "run.vtu", sheet, frames)
    with pytest.raises(ValueError, match="3 times given for 2 frames"):
        io.write_series(tmp_path / "run.pvd", sheet, frames, times=[0, 1, 2])
    with pytest.raises(ValueError, match="more frames"):
        io.write_series(tmp_path / "run.pvd", sheet, iter(frames), times=iter([0]))
    with pytest.raises(ValueError, match="at least one frame"):
        io.write_series(tmp_path / "run.pvd", sheet, iter([]))


def test_bad_inputs_raise(tmp_path, sheet):
    n, S, T = sheet.n_nodes, sheet.n_springs, sheet.n_triangles
    out = tmp_path / "bad.vtu"
    bad = [
        ({"x": np.zeros((n, 2))}, r"x must have shape"),
        ({"x": np.zeros(3 * n + 1)}, r"x must have shape"),
        ({"x": np.full((n, 3), np.nan)}, r"x is not finite"),
        ({"x": sheet.points, "reference": np.zeros((n + 1, 3))}, r"reference must have shape"),
        ({"gradient": np.zeros((n, 4))}, r"gradient must have shape"),
        ({"point_data": {"p": np.zeros(n + 1)}}, r"point_data 'p'"),
        ({"point_data": {"height": np.zeros(n)}}, r"clashes"),
        ({"cell_data": {"c": np.zeros(S + T + 1)}}, r"cell_data 'c' has shape"),
        ({"cell_data": {"c": {"tetra": np.zeros(3)}}}, r"no \['tetra'\] block"),
        ({"cell_data": {"c": {"line": np.zeros(T)}}}, r"cell_data 'c'\['line'\]"),
    ]
    for kwargs, message in bad:
        with pytest.raises(ValueError, match=message):
            io.write_vtu(out, sheet, **kwargs)
    assert not out.exists()


def test_ambiguous_cell_data_needs_a_block():
    # as many springs as triangles: a length-2 array could belong to either
    tiny = lattices.Lattice(
        [[0, 0], [1, 0], [1, 1], [0, 1]],
        [[0, 1, 2], [0, 2, 3]],
        [[0, 1], [2, 3]],
        rest_length=1.0,
        stiffness=1.0,
    )
    with pytest.raises(ValueError, match="ambiguous"):
        io.to_meshes(tiny, cell_data={"c": np.zeros(2)})
    mixed = io.to_meshes(tiny, cell_data={"m": {"triangle": [1, 2], "line": [0.5, 1.5]}})
    np.testing.assert_array_equal(mixed["surface"].cell_data["m"][0], [1, 2])
    np.testing.assert_array_equal(mixed["springs"].cell_data["m"][0], [0.5, 1.5])
    mesh = io.to_meshes(tiny, cell_data={"c": {"triangle": [1.0, 2.0]}})
    np.testing.assert_array_equal(mesh["surface"].cell_data["c"][0], [1, 2])
    assert "c" not in mesh["springs"].cell_data  # no padding onto the springs


def _png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_snapshot_png(tmp_path, sheet, state, monkeypatch):
    x, _ = state
    monkeypatch.delenv("VTK_DEFAULT_OPENGL_WINDOW", raising=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path = io.snapshot_png(
            tmp_path / "png" / "shot.png",
            sheet,
            x,
            window_size=(320, 200),
            title="sheet",
            springs=True,
        )
    if path is None:
        pytest.skip(f"off-screen rendering unavailable here: {caught[0].message}")
    assert "VTK_DEFAULT_OPENGL_WINDOW" not in os.environ  # set for the render only
    assert _png_size(path) == (320, 200)
    import matplotlib.image

    img = matplotlib.image.imread(path)
    assert img.shape[:2] == (200, 320)
    assert np.ptp(img[..., :3]) > 0.1  # something was drawn


def test_snapshot_png_warns_once_when_rendering_fails(tmp_path, sheet, monkeypatch):
    class NoGL:
        def __init__(self, *args, **kwargs):
            raise RuntimeError("no OpenGL context")

    monkeypatch.setattr(pv, "Plotter", NoGL)
    with pytest.warns(RuntimeWarning, match="PNG snapshots are skipped.*no OpenGL") as caught:
        assert io.snapshot_png(tmp_path / "x.png", sheet) is None
    assert len(caught) == 1
    assert not (tmp_path / "x.png").exists()


def test_snapshot_png_rejects_a_blank_render(tmp_path, sheet, monkeypatch):
    # a context that "renders" but draws nothing (seen with broken GL drivers)
    def blank(self, filename=None, **kwargs):
        return np.zeros((self.window_size[1], self.window_size[0], 3), np.uint8)

    monkeypatch.setattr(pv.Plotter, "screenshot", blank)
    with pytest.warns(RuntimeWarning, match="blank") as caught:
        assert io.snapshot_png(tmp_path / "x.png", sheet, window_size=(64, 48)) is None
    assert len(caught) == 1


def test_snapshot_png_warns_once_without_pyvista(tmp_path, sheet, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyvista", None)  # import now raises ImportError
    with pytest.warns(RuntimeWarning, match="pyvista cannot be imported") as caught:
        assert io.snapshot_png(tmp_path / "x.png", sheet) is None
    assert len(caught) == 1


def test_snapshot_png_bad_input_raises(tmp_path, sheet):
    with pytest.raises(ValueError, match="x must have shape"):
        io.snapshot_png(tmp_path / "x.png", sheet, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="unknown scalars"):
        io.snapshot_png(tmp_path / "x.png", sheet, scalars="pressure")
    with pytest.raises(ValueError, match="view must be one of"):
        io.snapshot_png(tmp_path / "x.png", sheet, view="top")
