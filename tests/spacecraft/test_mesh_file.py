"""A spacecraft from a mesh file: materials from names or shape, keypoints given or
picked, the record's size by hand, and each bad input in one line naming the file."""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

from satpose.errors import SatposeError, SatposeWarning
from satpose.spacecraft.mesh_file import MLI, ROD, SOLAR, STRUCTURE, load_mesh_spacecraft

#: bus: a unit cube on z = 0; wing: 2 x 0.5 x 0.01 m, from x = 0.5 to 2.5 at z = 0.5
BUS_CORNERS = [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (0.0, 1.0)]


def bus_and_wing(scale: float = 1.0) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    bus = trimesh.creation.box((1.0, 1.0, 1.0))
    bus.apply_translation([0.0, 0.0, 0.5])
    wing = trimesh.creation.box((2.0, 0.5, 0.01))
    wing.apply_translation([1.5, 0.0, 0.5])
    bus.apply_scale(scale)
    wing.apply_scale(scale)
    return bus, wing


def write_mesh(folder: Path, ext: str, scale: float = 1.0) -> Path:
    """The bus and wing as one file: OBJ (with its .mtl naming gold foil and solar
    cells), GLB (two named materials), STL or PLY (no names)."""
    bus, wing = bus_and_wing(scale)
    path = folder / f"sat.{ext}"
    if ext == "obj":
        lines = ["mtllib sat.mtl"]
        for k, (part, mat) in enumerate(((bus, "gold_foil"), (wing, "solar_cells"))):
            base = 1 + (0 if k == 0 else len(bus.vertices))
            lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in part.vertices]
            lines.append(f"usemtl {mat}")
            lines += [f"f {a + base} {b + base} {c + base}" for a, b, c in part.faces]
        path.write_text("\n".join(lines) + "\n")
        (folder / "sat.mtl").write_text(
            "newmtl gold_foil\nKd 1 0.8 0\nnewmtl solar_cells\nKd 0 0 1\n"
        )
    elif ext == "glb":
        from trimesh.visual.material import PBRMaterial

        bus.visual = trimesh.visual.TextureVisuals(material=PBRMaterial(name="Kapton_MLI"))
        wing.visual = trimesh.visual.TextureVisuals(material=PBRMaterial(name="SolarPanel"))
        path.write_bytes(trimesh.Scene({"bus": bus, "wing": wing}).export(file_type="glb"))
    else:
        path.write_bytes(trimesh.util.concatenate([bus, wing]).export(file_type=ext))
    return path


def _materials_by_part(mesh) -> tuple[set[int], set[int]]:
    """Material ids of the triangles inside the bus and of those out on the wing."""
    tri = mesh.vertices.reshape(-1, 3, 3)
    mats = mesh.materials[::3]
    on_wing = ((tri[..., 0] > 0.5 - 1e-9) & (np.abs(tri[..., 2] - 0.5) < 0.005 + 1e-9)).all(1)
    return set(mats[~on_wing].tolist()), set(mats[on_wing].tolist())


@pytest.mark.parametrize("ext", ["obj", "glb", "stl", "ply"])
def test_record_of_a_bus_and_wing(tmp_path, ext):
    path = write_mesh(tmp_path, ext)
    sc, mesh = load_mesh_spacecraft(path)
    # hand values: box x -0.5..2.5, y -0.5..0.5, z 0..1
    np.testing.assert_allclose(sc.extent, [3.0, 1.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(sc.centre, [1.0, 0.0, 0.5], atol=1e-9)
    far = np.linalg.norm([2.5, 0.25, 0.505])  # the wing's outer corner
    assert sc.bounding_radius == pytest.approx(far, abs=1e-9)
    assert sc.mesh == path.name
    assert sc.mesh_sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert sc.name == "sat"
    assert mesh.n_triangles == 24 and not mesh.closed
    assert np.allclose(np.linalg.norm(mesh.normals, axis=1), 1.0)
    bus, wing = _materials_by_part(mesh)
    assert bus == {MLI} and wing == {SOLAR}  # by name (obj, glb) or by shape (stl, ply)
    # span: 99 % of the area lies nearer the centre than the bus's far corners (1.658 m,
    # the farthest points) and the bus's far face (3/4 of the area is the bus) lies
    # beyond 1.5 m
    assert 1.5 < sc.span < np.linalg.norm([1.5, 0.5, 0.5])


def test_material_names_rule():
    from satpose.spacecraft.mesh_file import material_of

    assert material_of("Solar_Array_Cells") == SOLAR
    assert material_of("HGA boom") == ROD
    assert material_of("aluminium_frame") == STRUCTURE
    assert material_of("gold blanket") == MLI
    assert material_of("Material.001") == MLI  # a name that says nothing: foil
    assert material_of(None) is None and material_of("") is None


def test_names_decide_over_shape(tmp_path):
    """A thin flat wing named as structure is structure, and a bus named as cells is cells."""
    from trimesh.visual.material import PBRMaterial

    bus, wing = bus_and_wing()
    bus.visual = trimesh.visual.TextureVisuals(material=PBRMaterial(name="cell_stack"))
    wing.visual = trimesh.visual.TextureVisuals(material=PBRMaterial(name="aluminium_frame"))
    path = tmp_path / "named.glb"
    path.write_bytes(trimesh.Scene({"bus": bus, "wing": wing}).export(file_type="glb"))
    _, mesh = load_mesh_spacecraft(path)
    assert _materials_by_part(mesh) == ({SOLAR}, {STRUCTURE})


def test_keypoints_picked_on_the_hull(tmp_path):
    sc, _ = load_mesh_spacecraft(write_mesh(tmp_path, "stl"))
    assert sc.n_keypoints == 12 and "keypoints_from" in sc.extra
    kp = sc.keypoints
    assert len(np.unique(np.round(kp, 9), axis=0)) == 12
    # the hull's 12 vertices: the bus's 8 corners and the wing's 4 outer ones (STL: float32)
    bus, wing = bus_and_wing()
    corners = np.concatenate([bus.vertices, wing.vertices[wing.vertices[:, 0] > 2]])
    assert all(np.linalg.norm(corners - k, axis=1).min() < 1e-6 for k in kp)
    # the first is a bus corner on the x = -0.5 face, farthest from the centre (1, 0, 0.5)
    assert kp[0][0] == pytest.approx(-0.5)


def test_farthest_point_sampling_by_hand():
    from satpose.spacecraft.mesh_file import spread_points

    line = np.array([[x, 0.0, 0.0] for x in range(11)], dtype=float)
    # farthest from x = 1: 10; then farthest from it: 0; then the midpoint 5
    got = spread_points(line, 3, np.array([1.0, 0.0, 0.0]))
    np.testing.assert_array_equal(got[:, 0], [10.0, 0.0, 5.0])
    assert len(spread_points(line[:2], 12, np.zeros(3))) == 2


@pytest.mark.parametrize("form", ["list", "dict"])
def test_keypoints_file(tmp_path, form):
    pts = [BUS_CORNERS[1], BUS_CORNERS[3], BUS_CORNERS[5], BUS_CORNERS[7], [2.5, 0.25, 0.505]]
    data = pts if form == "list" else {"keypoints": pts, "edges": [[0, 1], [1, 3]]}
    kp_file = tmp_path / "kp.json"
    kp_file.write_text(json.dumps(data))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # all on the surface: no warning
        sc, _ = load_mesh_spacecraft(write_mesh(tmp_path, "ply"), kp_file, name="boxsat")
    np.testing.assert_array_equal(sc.keypoints, pts)
    assert sc.edges == (() if form == "list" else ((0, 1), (1, 3)))
    assert sc.name == "boxsat" and "keypoints_from" not in sc.extra


def test_span_scales_with_the_mesh(tmp_path):
    a, _ = load_mesh_spacecraft(write_mesh(tmp_path, "stl"))
    (tmp_path / "b").mkdir()
    b, _ = load_mesh_spacecraft(write_mesh(tmp_path / "b", "stl", scale=2.0))
    assert b.span == pytest.approx(2 * a.span, rel=1e-9)
    assert b.distance_scale == pytest.approx(2 * a.distance_scale, rel=1e-9)


def test_span_rule_gives_tango_about_its_hand_set_span():
    """The rule applied to Tango's mesh (about its box centre) is within 5 % of 0.6 m."""
    from satpose.render.mesh import tango_mesh
    from satpose.spacecraft.mesh_file import outline_span

    m = tango_mesh()
    surf = trimesh.Trimesh(m.vertices, np.arange(len(m.vertices)).reshape(-1, 3))
    assert outline_span(surf, surf.bounds.mean(axis=0)) == pytest.approx(0.6, rel=0.05)


def test_relay_record_agrees_with_its_mesh():
    from satpose.render.relay_mesh import relay_mesh
    from satpose.spacecraft import builtin
    from satpose.spacecraft.mesh_file import outline_span, surface_distance

    sc, m = builtin("relay"), relay_mesh()
    surf = trimesh.Trimesh(m.vertices, np.arange(len(m.vertices)).reshape(-1, 3))
    centre = surf.bounds.mean(axis=0)
    np.testing.assert_allclose(sc.centre, centre, atol=0.01)
    assert sc.span == pytest.approx(outline_span(surf, centre), rel=0.01)
    np.testing.assert_allclose(sc.extent, surf.extents, atol=1e-3)
    radius = np.linalg.norm(m.vertices, axis=1).max()
    assert radius <= sc.bounding_radius < radius + 0.01
    assert sc.n_keypoints == 12
    assert surface_distance(surf, sc.keypoints).max() < 1e-9
    d = np.linalg.norm(sc.keypoints[:, None] - sc.keypoints[None], axis=2)
    assert (d + np.eye(sc.n_keypoints)).min() > 0.1  # distinct and spread
    # every turn has a lever: the first relay's keypoints lay within 0.45 m of x = 0,
    # and its poses turned far about the wing for a few pixels (docs/own_spacecraft.md)
    assert np.ptp(sc.keypoints, axis=0).min() > 1.0
    assert {i for e in sc.edges for i in e} == set(range(sc.n_keypoints))
    assert sc.identity != builtin("tango").identity


# -- bad input ----------------------------------------------------------------------------
def _one_line(err: BaseException | Warning, path: Path) -> str:
    text = str(err)
    assert "\n" not in text and str(path) in text
    return text


@pytest.mark.parametrize(
    "content",
    [b"", b"this is not a mesh\n", b"v 0 0 0\nv 1 0 0\n"],
    ids=["empty", "text", "points"],
)
def test_unreadable_or_empty_mesh(tmp_path, content):
    path = tmp_path / "bad.obj"
    path.write_bytes(content)
    with pytest.raises(SatposeError) as e:
        load_mesh_spacecraft(path)
    _one_line(e.value, path)


def test_missing_and_garbage_files(tmp_path):
    with pytest.raises(SatposeError, match="no such mesh file"):
        load_mesh_spacecraft(tmp_path / "none.glb")
    path = tmp_path / "junk.glb"
    path.write_bytes(b"\x00\x01garbage" * 10)
    with pytest.raises(SatposeError) as e:
        load_mesh_spacecraft(path)
    _one_line(e.value, path)


def test_millimetres_warn_with_the_size(tmp_path):
    path = write_mesh(tmp_path, "stl", scale=1000.0)
    with pytest.warns(SatposeWarning) as rec:
        load_mesh_spacecraft(path)
    text = _one_line(rec[0].message, path)
    assert "3000.0 m" in text and "millimetres" in text


def test_fewer_than_four_keypoints(tmp_path):
    kp = tmp_path / "kp.json"
    kp.write_text(json.dumps(BUS_CORNERS[:3]))
    with pytest.raises(SatposeError, match="PnP needs at least 4") as e:
        load_mesh_spacecraft(write_mesh(tmp_path, "stl"), kp)
    _one_line(e.value, kp)
    kp.write_text("[[0, 0")
    with pytest.raises(SatposeError, match="JSON"):
        load_mesh_spacecraft(write_mesh(tmp_path, "stl"), kp)
    kp.write_text(json.dumps({"keypoints": BUS_CORNERS[:4], "edges": [[0, 7]]}))
    with pytest.raises(SatposeError, match="edge"):
        load_mesh_spacecraft(write_mesh(tmp_path, "stl"), kp)


def test_keypoint_far_from_the_surface_warns(tmp_path):
    kp = tmp_path / "kp.json"
    kp.write_text(json.dumps([*BUS_CORNERS[:4], [0.0, 0.0, 3.0]]))  # 2 m above the top face
    with pytest.warns(SatposeWarning) as rec:
        load_mesh_spacecraft(write_mesh(tmp_path, "stl"), kp)
    assert len(rec) == 1
    text = _one_line(rec[0].message, kp)
    assert "keypoint 4" in text and "2.000 m" in text
