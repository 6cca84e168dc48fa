"""`satpose validate`: each check is triggered by a crafted bad dataset, alone."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from satpose.cli import app
from satpose.data.example import write_example_dataset
from satpose.data.images import read_image_header
from satpose.data.validate import KINDS, validate_dataset

SIZE = (160, 100)


@pytest.fixture(scope="module")
def clean_speed(tmp_path_factory) -> Path:
    # train: img000001-4 (poses, masks, boxes, keypoints); test: img000005-6 (no poses)
    return write_example_dataset(
        tmp_path_factory.mktemp("clean") / "speed", n_train=4, n_test=2, size=SIZE
    )


@pytest.fixture()
def ds(clean_speed: Path, tmp_path: Path) -> Path:
    root = tmp_path / "speed"
    shutil.copytree(clean_speed, root)
    return root


def _rows(root: Path, split: str = "train") -> list[dict]:
    return json.loads((root / f"{split}.json").read_text())


def _save(root: Path, rows: list[dict], split: str = "train") -> None:
    (root / f"{split}.json").write_text(json.dumps(rows))  # NaN / Infinity allowed


def _edit(i: int, fn: Callable[[dict], None]) -> Callable[[Path], tuple[str, str]]:
    """A mutator that edits train row i; the problem is in train.json, at that label."""

    def mutate(root: Path) -> tuple[str, str]:
        rows = _rows(root)
        name = rows[i]["filename"]
        fn(rows[i])
        _save(root, rows)
        return str(root / "train.json"), rows[i].get("filename", name)

    return mutate


def _image(name: str, fn: Callable[[Path], None]) -> Callable[[Path], tuple[str, str]]:
    def mutate(root: Path) -> tuple[str, str]:
        path = root / "images" / "train" / name
        fn(path)
        return str(path), ""

    return mutate


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _set(key: str, value) -> Callable[[dict], None]:
    def fn(d: dict) -> None:
        d[key] = value

    return fn


def _bad_json(root: Path) -> tuple[str, str]:
    (root / "test.json").write_text('[{"filename": "img000005.jpg"')
    return str(root / "test.json"), ""


def _other_q_key(root: Path) -> tuple[str, str]:
    rows = _rows(root)
    rows[2] = {"filename": rows[2]["filename"], "q_vbs2tango_true": rows[2]["q_vbs2tango"]} | {
        k: v for k, v in rows[2].items() if k not in ("filename", "q_vbs2tango")
    }
    _save(root, rows)
    return str(root / "train.json"), ""


def _duplicate(root: Path) -> tuple[str, str]:
    rows = _rows(root)
    _save(root, [*rows, dict(rows[1])])
    return str(root / "train.json"), rows[1]["filename"]


def _missing_mask(root: Path) -> tuple[str, str]:
    (root / "masks" / "train" / "img000003.png").unlink()
    return str(root / "masks" / "train" / "img000003.png"), "img000003.jpg"


def _scale_q(f: float) -> Callable[[dict], None]:
    def fn(d: dict) -> None:
        d["q_vbs2tango"] = [v * f for v in d["q_vbs2tango"]]

    return fn


def _flip_z(d: dict) -> None:
    d["r_Vo2To_vbs_true"][2] *= -1


CASES: dict[str, Callable[[Path], tuple[str, str]]] = {
    "label_file": _bad_json,
    "label_row": _edit(1, _set("q_vbs2tango", [1.0, 0.0, 0.0])),
    "q_key": _other_q_key,
    "unsafe_filename": _edit(0, _set("filename", "../test/img000005.jpg")),
    "duplicate_filename": _duplicate,
    "missing_image": _image("img000002.jpg", Path.unlink),
    "unreadable_image": _image("img000002.jpg", lambda p: p.write_bytes(b"not an image")),
    "truncated_image": _image("img000004.jpg", _truncate),
    "image_size": _image(
        "img000001.jpg", lambda p: cv2.imwrite(str(p), np.zeros((90, 150), np.uint8))
    ),
    "image_channels": _image(
        "img000001.jpg", lambda p: cv2.imwrite(str(p), np.zeros((SIZE[1], SIZE[0], 3), np.uint8))
    ),
    "incomplete_pose": _edit(0, lambda d: d.pop("r_Vo2To_vbs_true")),
    "quaternion_nan": _edit(3, lambda d: d["q_vbs2tango"].__setitem__(1, float("nan"))),
    "quaternion_zero": _edit(2, _set("q_vbs2tango", [0.0, 0.0, 0.0, 0.0])),
    "quaternion_not_unit": _edit(1, _scale_q(1.01)),
    "translation_nonfinite": _edit(0, lambda d: d["r_Vo2To_vbs_true"].__setitem__(0, float("inf"))),
    "behind_camera": _edit(2, _flip_z),
    "outside_frame": _edit(3, _set("r_Vo2To_vbs_true", [60.0, 0.0, 10.0])),
    "bbox": _edit(1, lambda d: d.__setitem__("bbox", [50.0, 10.0, 40.0, 30.0])),
    "keypoints": _edit(0, lambda d: d.__setitem__("keypoints", d["keypoints"][:10])),
    "mask": _missing_mask,
}


def test_every_kind_has_a_case() -> None:
    assert set(CASES) == set(KINDS)


def test_clean_dataset_has_no_problems(clean_speed: Path) -> None:
    report = validate_dataset(clean_speed)
    assert report.problems == []
    assert report.splits == {"train": 4, "test": 2} and report.n_decoded == 6
    assert report.summary() == "6 labels in 2 splits, 6 images decoded, 0 problems"


@pytest.mark.parametrize("kind", list(CASES))
def test_each_check_reports_exactly_its_problem(ds: Path, kind: str) -> None:
    file, label = CASES[kind](ds)
    report = validate_dataset(ds)
    found = [(p.kind, p.file, p.label) for p in report.problems]
    assert found == [(kind, file, label)], [str(p) for p in report.problems]
    assert str(report.problems[0]).startswith(file)


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (_edit(0, _set("filename", "/etc/passwd")), "absolute path"),
        (_edit(0, _set("bbox", [0.0, 0.0, 170.0, 50.0])), "not within the 160x100 image"),
        (_edit(0, _set("mask", "../elsewhere.png")), "'..'"),
        (_edit(1, _scale_q(0.0)), "zero"),
    ],
)
def test_variants_of_checks(ds: Path, mutate, reason) -> None:
    file, label = mutate(ds)
    problems = validate_dataset(ds).problems
    assert len(problems) == 1 and reason in problems[0].reason and problems[0].label == label


def test_decode_modes(ds: Path) -> None:
    _truncate(ds / "images" / "test" / "img000006.jpg")
    sample = validate_dataset(ds, decode="sample", sample=2, seed=1)
    none = validate_dataset(ds, decode="none")
    assert sample.n_decoded == 2 and none.n_decoded == 0 and none.n_header_checked == 6
    for report in (sample, none):  # headers and end markers are read in every mode
        assert [p.kind for p in report.problems] == ["truncated_image"]


def test_png_headers(tmp_path: Path) -> None:
    gray, rgb = tmp_path / "g.png", tmp_path / "c.png"
    cv2.imwrite(str(gray), np.zeros((7, 9), np.uint8))
    cv2.imwrite(str(rgb), np.zeros((7, 9, 3), np.uint16))
    h = read_image_header(gray)
    assert (h.format, h.width, h.height, h.channels, h.bit_depth, h.complete) == (
        "png", 9, 7, 1, 8, True,
    )  # fmt: skip
    h = read_image_header(rgb)
    assert (h.channels, h.bit_depth) == (3, 16)
    _truncate(gray)
    assert read_image_header(gray).complete is False


def test_speedplus_layout_with_distortion(tmp_path: Path) -> None:
    root = write_example_dataset(tmp_path / "plus", layout="speedplus", n_train=2, n_test=1)
    assert validate_dataset(root).problems == []
    f = root / "synthetic" / "validation.json"
    rows = json.loads(f.read_text())
    rows[0]["r_Vo2To_vbs_true"] = [40.0, 0.0, 5.0]  # far off axis: folded by the distortion
    f.write_text(json.dumps(rows))
    found = [(p.kind, p.file) for p in validate_dataset(root).problems]
    assert found == [("outside_frame", str(f))]
    only = validate_dataset(root, splits=["train"])
    assert only.problems == [] and list(only.splits) == ["synthetic/train"]


# --- CLI ---------------------------------------------------------------------------

runner = CliRunner()


def test_cli_clean_exit_0(clean_speed: Path) -> None:
    res = runner.invoke(app, ["validate", str(clean_speed)])
    assert res.exit_code == 0, res.output
    assert (
        res.output.strip().splitlines()[-1] == "6 labels in 2 splits, 6 images decoded, 0 problems"
    )


def test_cli_problems_exit_1_and_json(ds: Path) -> None:
    file, label = CASES["behind_camera"](ds)
    res = runner.invoke(app, ["validate", str(ds), "--decode", "none"])
    assert res.exit_code == 1
    lines = res.output.strip().splitlines()
    assert (
        lines[0].startswith(f"{file}: {label}: translation z = ")
        and "behind the camera" in lines[0]
    )
    assert lines[-1] == "6 labels in 2 splits, 0 images decoded, 1 problem"
    res = runner.invoke(app, ["validate", str(ds), "--json"])
    assert res.exit_code == 1
    doc = json.loads(res.stdout)
    assert doc["n_problems"] == 1 and doc["problems"][0]["kind"] == "behind_camera"
    assert doc["problems"][0]["file"] == file and doc["ok"] is False


@pytest.mark.parametrize(
    "args", [["validate", "{tmp}"], ["validate", "{tmp}/nowhere"], ["validate"]]
)
def test_cli_not_a_dataset_exit_2_one_line(tmp_path: Path, args) -> None:
    res = runner.invoke(app, [a.format(tmp=tmp_path) for a in args])
    assert res.exit_code == 2
    assert res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1 and res.stderr.startswith("error: ")
    assert (
        "Traceback" not in res.output
        and res.exception is None
        or isinstance(res.exception, SystemExit)
    )


def test_cli_example(tmp_path: Path) -> None:
    res = runner.invoke(
        app, ["validate", "--example", str(tmp_path / "ex"), "--layout", "speedplus"]
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "ex" / "camera.json").is_file()
    assert res.output.strip().splitlines()[-1].endswith(", 0 problems")
