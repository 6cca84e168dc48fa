"""Rendering another spacecraft: a mesh file the test writes, the built-in relay, labels
that project the object's own keypoints, masks over its mesh, distances that scale
with its size, the dataset's record of it, the CLI, and Tango's draws unchanged."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from satpose.data.labels import read_labels
from satpose.errors import SatposeError
from satpose.geometry import Camera, project_points
from satpose.locks import LOCK_DIR
from satpose.render.scene import image_rng, sample_pose
from satpose.spacecraft import builtin, read_spacecraft, write_spacecraft

SMALL = (160, 100)
KEYPOINTS = [
    [-0.5, -0.5, 0.0],
    [0.5, 0.5, 1.0],
    [-0.5, 0.5, 1.0],
    [0.5, -0.5, 0.0],
    [2.5, 0.25, 0.505],
]


def _write_sat(folder: Path, ext: str = "glb", scale: float = 1.0) -> tuple[Path, Path]:
    """A unit-cube bus on z = 0 with a 2 x 0.5 m wing to +x, and a keypoint file."""
    folder.mkdir(parents=True, exist_ok=True)
    bus = trimesh.creation.box((1.0, 1.0, 1.0))
    bus.apply_translation([0.0, 0.0, 0.5])
    wing = trimesh.creation.box((2.0, 0.5, 0.01))
    wing.apply_translation([1.5, 0.0, 0.5])
    both = trimesh.util.concatenate([bus, wing])
    both.apply_scale(scale)
    path = folder / f"boxsat.{ext}"
    path.write_bytes(both.export(file_type=ext))
    kp = folder / "kp.json"
    kp.write_text(json.dumps({"keypoints": (np.array(KEYPOINTS) * scale).tolist()}))
    return path, kp


def _box_iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    area = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / area


def test_tango_pose_draws_are_unchanged():
    """Hand-recorded draws of seed 7 before sample_pose took a spacecraft."""
    cam = Camera.speed().scaled(320, 200)
    q, r = sample_pose(image_rng(7, "train", 1), cam, builtin("tango"))
    np.testing.assert_array_equal(
        q, [0.7676150648810134, 0.2384696991744376, 0.5945850477325152, -0.019181651552813418]
    )
    np.testing.assert_array_equal(r, [2.5152626440900976, -0.23732952724596432, 13.212134803491907])
    q0, r0 = sample_pose(image_rng(7, "train", 1), cam)  # the default is Tango
    np.testing.assert_array_equal(q0, q)
    np.testing.assert_array_equal(r0, r)


def test_distances_scale_with_the_object(tmp_path):
    """A mesh twice the size: the same draw puts it exactly twice as far (so it fills
    the same pixels), and it is rendered with the same mask box."""
    from satpose.render.scene import SceneParams
    from satpose.render.target import file_target, make_renderer

    cam = Camera.speed().scaled(320, 200)
    one = file_target(*_write_sat(tmp_path / "one"))
    two = file_target(*_write_sat(tmp_path / "two", scale=2.0))
    assert two.spacecraft.distance_scale == pytest.approx(2 * one.spacecraft.distance_scale)
    boxes = []
    for t in (one, two):
        q, r = sample_pose(image_rng(3, "train", 0), cam, t.spacecraft)
        boxes.append((q, r))
        ren = make_renderer(t, cam)
        mask = ren.render(q, r, SceneParams())[1]
        ren.release()
        ys, xs = np.nonzero(mask)
        boxes[-1] = (q, r, [xs.min(), ys.min(), xs.max(), ys.max()])
    np.testing.assert_allclose(boxes[1][0], boxes[0][0])
    np.testing.assert_allclose(boxes[1][1], 2 * boxes[0][1], rtol=1e-9)
    assert np.abs(np.subtract(boxes[1][2], boxes[0][2])).max() <= 1
    # the median distance over many draws is the span's share of Tango's 10 m
    d = [
        np.linalg.norm(sample_pose(image_rng(0, "s", i), cam, one.spacecraft)[1])
        for i in range(400)
    ]
    assert np.median(d) == pytest.approx(10.0 * one.spacecraft.distance_scale, rel=0.1)


@pytest.fixture(scope="module")
def mesh_dataset(tmp_path_factory):
    from satpose.render import render_dataset
    from satpose.render.target import file_target

    base = tmp_path_factory.mktemp("mesh_render")
    path, kp = _write_sat(base / "src", "glb")
    target = file_target(path, kp)
    kw = dict(n_train=5, n_test=1, size=(320, 200), seed=2, progress=False)
    return render_dataset(base / "out", target=target, **kw), target, kw


def test_labels_project_the_objects_keypoints(mesh_dataset):
    from satpose.data.layout import Dataset

    root, target, _ = mesh_dataset
    ds = Dataset.open(root)
    sc = target.spacecraft
    n_full = 0
    for split in ("train", "test"):
        s = ds.split(split)
        for lb in s.labels:
            uv = np.asarray(lb.extra["keypoints"])
            assert uv.shape == (5, 2) and len(lb.extra["keypoints_visible"]) == 5
            np.testing.assert_allclose(
                uv, project_points(sc.keypoints, lb.q, lb.r, ds.camera), atol=1e-6, rtol=0
            )
            mask = cv2.imread(str(s.mask_path(lb)), cv2.IMREAD_GRAYSCALE)
            proj = project_points(target.mesh.vertices, lb.q, lb.r, ds.camera)
            want = [*proj.min(axis=0), *proj.max(axis=0)]
            if want[0] < 0 or want[1] < 0 or want[2] > 319 or want[3] > 199:
                continue  # truncated by the edge
            n_full += 1
            assert _box_iou(lb.extra["bbox"], want) >= 0.9, lb.filename
            assert mask.any()
    assert n_full >= 3


def test_dataset_records_the_object(mesh_dataset):
    root, target, _ = mesh_dataset
    assert read_spacecraft(root) == target.spacecraft
    copy = root / "spacecraft" / target.source.name
    assert copy.read_bytes() == target.source.read_bytes()
    manifest = json.loads((root / ".render" / "manifest.json").read_text())
    assert manifest["spacecraft"]["identity"] == target.spacecraft.identity


def test_resume_refuses_another_object(mesh_dataset, tmp_path):
    from satpose.render import render_dataset
    from satpose.render.target import builtin_target

    root, target, kw = mesh_dataset
    render_dataset(root, target=target, **kw)  # the same object resumes (nothing to do)
    with pytest.raises(SatposeError, match="other parameters"):
        render_dataset(root, target=builtin_target("relay"), **kw)
    with pytest.raises(SatposeError, match="other parameters"):
        render_dataset(root, **kw)  # Tango
    # a Tango render's manifest names no spacecraft, so older Tango renders resume
    small = dict(n_train=1, n_test=0, size=(64, 40), progress=False)
    tango = render_dataset(tmp_path / "t", **small)
    assert "spacecraft" not in json.loads((tango / ".render" / "manifest.json").read_text())
    assert read_spacecraft(tango).name == "tango" and (tango / "spacecraft.json").is_file()
    with pytest.raises(SatposeError, match="other parameters"):
        render_dataset(tango, target=target, **small)


def test_relay_renders(tmp_path):
    from satpose.render import render_dataset
    from satpose.render.target import builtin_target

    root = render_dataset(
        tmp_path, n_train=3, n_test=0, size=SMALL, seed=1, progress=False,
        target=builtin_target("relay"),
    )  # fmt: skip
    sc = read_spacecraft(root)
    assert sc.name == "relay" and sc.n_keypoints == 12
    for lb in read_labels(root / "train.json"):
        np.testing.assert_allclose(
            lb.extra["keypoints"],
            project_points(sc.keypoints, lb.q, lb.r, Camera.speed().scaled(*SMALL)),
            atol=1e-6,
        )
        assert lb.extra["bbox"] is not None
        assert np.linalg.norm(lb.r) > 3.0 * sc.distance_scale


def test_worker_processes_render_the_same_object(mesh_dataset, tmp_path):
    """The spawned workers get the mesh with the plan: the same bytes as one process."""
    from satpose.render import render_dataset

    root, target, kw = mesh_dataset
    other = render_dataset(tmp_path / "w", target=target, workers=2, **kw)
    for f in sorted(root.rglob("*.*")):
        if ".render" not in f.parts and LOCK_DIR not in f.parts:
            assert (other / f.relative_to(root)).read_bytes() == f.read_bytes(), f


def test_open_mesh_is_drawn_double_sided():
    """One square seen from behind its normal: drawn for an open mesh, culled if the
    mesh were closed (so the culling switch is what the check sees)."""
    from satpose.render.mesh import MLI, Mesh, assemble, quad
    from satpose.render.renderer import Renderer
    from satpose.render.scene import SceneParams

    sq = assemble(
        [quad([-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0], MLI, np.array([0, 0, 1.0]))]
    )
    cam = Camera.speed().scaled(*SMALL)
    q, r = np.array([1.0, 0, 0, 0]), np.array([0.0, 0.0, 30.0])  # camera on -z: the back
    for closed, drawn in ((False, True), (True, False)):
        mesh = Mesh(sq.vertices, sq.normals, sq.materials, sq.anchors, closed)
        ren = Renderer(cam, mesh=mesh)
        assert ren.layers(q, r, SceneParams()).mask.any() == drawn
        ren.release()


def test_crops_of_a_mesh_and_cut_from_its_dataset(mesh_dataset, tmp_path):
    from satpose.data.crops import crop_camera, cut_shards, read_crops
    from satpose.render.crops import render_shards

    root, target, _ = mesh_dataset
    render_shards(tmp_path / "r", seed=1, n=2, shard=2, crop=48, size=SMALL, target=target)
    cs = read_crops(tmp_path / "r")
    assert cs.kp.shape == (2, 5, 2)
    assert read_spacecraft(tmp_path / "r") == target.spacecraft
    with pytest.raises(SatposeError, match="spacecraft.json"):
        render_shards(tmp_path / "r", seed=1, n=4, shard=2, crop=48, size=SMALL)  # Tango
    cut_shards(root, tmp_path / "c", seed=3, limit=3, shard=3, crop=48)
    cut = read_crops(tmp_path / "c")
    assert cut.kp.shape == (3, 5, 2)
    assert read_spacecraft(tmp_path / "c") == target.spacecraft
    cam = crop_camera(cut)
    uv = project_points(target.spacecraft.keypoints, cut.q[0], cut.r[0], cam)
    x0, y0, w, _ = cut.crop[0]
    np.testing.assert_allclose(cut.kp[0], (uv - [x0, y0]) * 48 / w + 0.5 * (48 / w - 1), atol=1e-3)


# -- the command line ---------------------------------------------------------------------
def _main(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    from satpose.cli import main

    monkeypatch.setattr(sys, "argv", ["satpose", *args])
    monkeypatch.delenv("SATPOSE_DEBUG", raising=False)
    code = 0
    try:
        main()
    except SystemExit as e:
        code = int(e.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_renders_a_mesh(tmp_path):
    from typer.testing import CliRunner

    from satpose.cli import app

    path, kp = _write_sat(tmp_path / "src", "stl")
    args = ["render", str(tmp_path / "o"), "--train", "2", "--size", "160x100", "--mesh", str(path)]
    res = CliRunner().invoke(app, [*args, "--keypoints", str(kp), "--no-progress"])
    assert res.exit_code == 0, res.output
    sc = read_spacecraft(tmp_path / "o")
    assert sc.n_keypoints == 5 and (tmp_path / "o" / "spacecraft" / "boxsat.stl").is_file()
    assert len(read_labels(tmp_path / "o" / "train.json")[0].extra["keypoints"]) == 5
    res = CliRunner().invoke(
        app,
        [
            "render",
            str(tmp_path / "p"),
            "--train",
            "1",
            "--size",
            "64x40",
            "--mesh",
            str(path),
            "--no-progress",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "picked 12" in res.output and read_spacecraft(tmp_path / "p").n_keypoints == 12
    res = CliRunner().invoke(
        app,
        [
            "render",
            str(tmp_path / "q"),
            "--train",
            "1",
            "--size",
            "64x40",
            "--spacecraft",
            "relay",
            "--no-progress",
        ],
    )
    assert res.exit_code == 0, res.output
    assert read_spacecraft(tmp_path / "q").name == "relay"


def test_cli_bad_mesh_is_one_line_and_mm_is_a_warning(tmp_path, monkeypatch, capsys):
    bad = tmp_path / "bad.obj"
    bad.write_text("nothing here\n")
    code, _, err = _main(
        monkeypatch, capsys, "render", str(tmp_path / "o"), "--train", "1", "--mesh", str(bad)
    )
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert err.startswith(f"error: {bad}")
    assert not (tmp_path / "o").exists()  # read before anything is written
    code, _, err = _main(
        monkeypatch, capsys, "render", str(tmp_path / "o"), "--train", "1", "--spacecraft", "nope"
    )
    assert code == 2 and "unknown spacecraft 'nope'" in err
    mm, _ = _write_sat(tmp_path / "mm", "ply", scale=1000.0)
    code, _, err = _main(
        monkeypatch, capsys, "render", str(tmp_path / "m"), "--train", "1", "--size", "64x40",
        "--mesh", str(mm), "--no-progress",
    )  # fmt: skip
    assert code == 0, err
    warning = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    assert len(warning) == 1 and str(mm) in warning[0] and "3000.0 m" in warning[0]
    assert "Warning" not in err  # no Python warning text


def test_more_of_a_dataset_s_object(mesh_dataset, tmp_path):
    from satpose.data.crops import read_crops
    from satpose.render.crops import render_shards
    from satpose.render.target import dataset_target, load_target

    root, target, _ = mesh_dataset
    again = load_target(str(root))  # --spacecraft DATA
    assert (
        again.spacecraft == target.spacecraft and again.source == root / "spacecraft" / "boxsat.glb"
    )
    np.testing.assert_array_equal(again.mesh.vertices, target.mesh.vertices)
    np.testing.assert_array_equal(again.mesh.materials, target.mesh.materials)
    render_shards(tmp_path / "r", seed=1, n=2, shard=2, crop=48, size=SMALL, target=again)
    assert read_crops(tmp_path / "r").kp.shape == (2, 5, 2)
    assert read_spacecraft(tmp_path / "r") == target.spacecraft
    assert (tmp_path / "r" / "spacecraft" / "boxsat.glb").is_file()  # and its crops can too
    assert dataset_target(tmp_path / "r").spacecraft == target.spacecraft
    relay = tmp_path / "relay"
    write_spacecraft(relay, builtin("relay"))
    assert load_target(str(relay)).spacecraft == builtin("relay")
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    (copy / "spacecraft" / "boxsat.glb").write_bytes(b"changed")
    with pytest.raises(SatposeError, match="boxsat.glb: not the file"):
        dataset_target(copy)
    (copy / "spacecraft" / "boxsat.glb").unlink()
    with pytest.raises(SatposeError, match="boxsat.glb: missing"):
        dataset_target(copy)
