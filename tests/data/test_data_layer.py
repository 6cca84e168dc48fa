"""SPEED / SPEED+ label files, layouts and Kelvins submissions: exact round trips."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from satpose.data import (
    Q_KEY,
    R_KEY,
    Dataset,
    Label,
    SubmissionRow,
    detect_layout,
    label_from_dict,
    label_to_dict,
    read_labels,
    read_submission,
    split_paths,
    write_labels,
    write_split,
    write_submission,
)
from satpose.data.example import write_example_dataset
from satpose.data.layout import write_camera
from satpose.errors import SatposeError
from satpose.geometry import Camera

# A row as published in SPEED's train.json (values from its first label).
SPEED_ROW = (
    '{"filename": "img000001.jpg", "q_vbs2tango": [-0.419541, -0.484436, -0.214179, 0.73718],'
    ' "r_Vo2To_vbs_true": [-0.21081, -0.094466, 6.705986]}'
)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
names = st.text(
    alphabet=st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), min_size=1, max_size=20
)
extras = st.dictionaries(
    st.sampled_from(["bbox", "keypoints", "mask", "background", "distance", "note"]),
    st.one_of(finite, st.text(max_size=8), st.lists(finite, max_size=4), st.booleans()),
    max_size=3,
)


@st.composite
def labels(draw):
    q = draw(st.one_of(st.none(), st.lists(finite, min_size=4, max_size=4)))
    r = draw(st.one_of(st.none(), st.lists(finite, min_size=3, max_size=3)))
    return Label(
        draw(names),
        None if q is None else np.array(q),
        None if r is None else np.array(r),
        draw(extras),
    )


def _same(a: Label, b: Label) -> bool:
    def eq(x, y):
        if x is None or y is None:
            return x is None and y is None
        return np.array_equal(x, y)  # bit-exact (floats only; no NaN drawn)

    return a.filename == b.filename and eq(a.q, b.q) and eq(a.r, b.r) and a.extra == b.extra


@pytest.mark.parametrize("layout", ["speed", "speedplus"])
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(rows=st.lists(labels(), max_size=6))
def test_labels_round_trip_exactly(tmp_path: Path, layout, rows) -> None:
    path = tmp_path / layout / "sub" / "train.json"
    write_labels(path, rows, layout=layout)
    back = read_labels(path)
    assert len(back) == len(rows)
    assert all(_same(a, b) for a, b in zip(rows, back, strict=True))
    raw = json.loads(path.read_text(encoding="utf-8"))
    for lb, d in zip(rows, raw, strict=True):
        standard = ["filename"]
        standard += [Q_KEY[layout]] if lb.q is not None else []
        standard += [R_KEY] if lb.r is not None else []
        assert list(d)[: len(standard)] == standard  # published key names and order
        assert list(d)[len(standard) :] == list(lb.extra)  # extras after, in order
        if lb.q is not None:
            assert d[Q_KEY[layout]] == lb.q.tolist()  # floats unchanged
    assert [p.name for p in path.parent.iterdir()] == ["train.json"]  # no temp file left


def test_published_speed_row_is_reproduced_byte_for_byte() -> None:
    d = json.loads(SPEED_ROW)
    lb = label_from_dict(d)
    assert lb.q.tolist() == [-0.419541, -0.484436, -0.214179, 0.73718]
    assert json.dumps(label_to_dict(lb, "speed")) == SPEED_ROW
    plus = label_to_dict(lb, "speedplus")
    assert list(plus) == ["filename", "q_vbs2tango_true", "r_Vo2To_vbs_true"]


def test_either_quaternion_key_is_read_and_test_rows_have_no_pose() -> None:
    a = label_from_dict({"filename": "a.jpg", "q_vbs2tango_true": [1, 0, 0, 0], R_KEY: [0, 0, 5]})
    assert a.q.tolist() == [1.0, 0.0, 0.0, 0.0] and a.r.tolist() == [0.0, 0.0, 5.0]
    t = label_from_dict({"filename": "b.jpg"})
    assert t.q is None and t.r is None and not t.has_pose
    assert label_to_dict(t, "speed") == {"filename": "b.jpg"}


@pytest.mark.parametrize(
    ("row", "needle"),
    [
        ({"q_vbs2tango": [1, 0, 0, 0]}, "filename"),
        ({"filename": "a.jpg", "q_vbs2tango": [1, 0, 0]}, "q_vbs2tango must be a list of 4"),
        ({"filename": "a.jpg", R_KEY: [0, "x", 1]}, "r_Vo2To_vbs_true must be a list of 3"),
        (
            {"filename": "a.jpg", "q_vbs2tango": [1, 0, 0, 0], "q_vbs2tango_true": [0, 1, 0, 0]},
            "differ",
        ),
        ([1, 2], "JSON object"),
    ],
)
def test_bad_rows_name_their_source(row, needle) -> None:
    with pytest.raises(SatposeError, match=needle) as e:
        label_from_dict(row, source="train.json[3]")
    assert str(e.value).startswith("train.json[3]")


@pytest.mark.parametrize(
    ("text", "needle"), [("{not json", "not valid JSON"), ('{"a": 1}', "expected a JSON list")]
)
def test_read_labels_errors_name_the_file(tmp_path: Path, text, needle) -> None:
    f = tmp_path / "train.json"
    f.write_text(text)
    with pytest.raises(SatposeError, match=needle) as e:
        read_labels(f)
    assert str(e.value).startswith(str(f))
    with pytest.raises(SatposeError, match="file not found"):
        read_labels(tmp_path / "missing.json")


# --- submissions -------------------------------------------------------------------


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    poses=st.lists(
        st.tuples(
            st.lists(finite, min_size=4, max_size=4), st.lists(finite, min_size=3, max_size=3)
        ),
        max_size=5,
    ),
    challenge=st.sampled_from(["speed", "speedplus"]),
)
def test_submission_round_trip_exactly(tmp_path: Path, poses, challenge) -> None:
    domains = ["lightbox", "sunlamp"]
    rows = [
        SubmissionRow(
            f"img{i:06d}.jpg",
            np.array(q),
            np.array(r),
            domains[i % 2] if challenge == "speedplus" else None,
        )
        for i, (q, r) in enumerate(poses)
    ]
    path = tmp_path / challenge / "submission.csv"
    write_submission(path, rows, challenge=challenge)
    back = read_submission(path)
    assert len(back) == len(rows)
    for a, b in zip(rows, back, strict=True):
        assert (a.filename, a.domain) == (b.filename, b.domain)
        assert np.array_equal(a.q, b.q) and np.array_equal(a.r, b.r)


def test_submission_formats_are_the_kelvins_ones(tmp_path: Path) -> None:
    q, r = np.array([0.5, -0.5, 0.5, 0.5]), np.array([0.1, -0.2, 7.25])
    f19, f21 = tmp_path / "s2019.csv", tmp_path / "s2021.csv"
    write_submission(f19, [SubmissionRow("img000001.jpg", q, r)], challenge="speed")
    write_submission(f21, [SubmissionRow("img000001.jpg", q, r, "sunlamp")], challenge="speedplus")
    assert f19.read_text() == "img000001.jpg,0.5,-0.5,0.5,0.5,0.1,-0.2,7.25\n"
    assert f21.read_text() == "sunlamp,img000001.jpg,0.5,-0.5,0.5,0.5,0.1,-0.2,7.25\n"
    # a header written by another tool is skipped
    f = tmp_path / "with_header.csv"
    f.write_text("filename,q1,q2,q3,q4,r1,r2,r3\n" + f19.read_text())
    assert read_submission(f)[0].r.tolist() == [0.1, -0.2, 7.25]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("a.jpg,1,0,0,0,0,0\n", "expected 8 (SPEED) or 9 (SPEED+) columns, got 7"),
        ("moon,a.jpg,1,0,0,0,0,0,1\n", "domain must be lightbox or sunlamp"),
        ("a.jpg,1,0,zero,0,0,0,1\n", "'zero' is not a number"),
        ("a.jpg,1,0,0,0,0,0,1\nlightbox,b.jpg,1,0,0,0,0,0,1\n", "expected 8 columns, got 9"),
    ],
)
def test_bad_submission_names_file_and_line(tmp_path: Path, text, needle) -> None:
    f = tmp_path / "sub.csv"
    f.write_text(text)
    with pytest.raises(SatposeError, match=re.escape(needle)) as e:
        read_submission(f)
    assert str(e.value).startswith(f"{f}:")


def test_write_submission_refuses_bad_rows(tmp_path: Path) -> None:
    q, r = np.array([1.0, 0, 0, 0]), np.array([0, 0, 5.0])
    with pytest.raises(SatposeError, match="domain"):
        write_submission(tmp_path / "s.csv", [SubmissionRow("a.jpg", q, r)], challenge="speedplus")
    with pytest.raises(SatposeError, match="not finite"):
        write_submission(
            tmp_path / "s.csv", [SubmissionRow("a.jpg", q * np.nan, r)], challenge="speed"
        )
    with pytest.raises(SatposeError, match="duplicate"):
        write_submission(tmp_path / "s.csv", [SubmissionRow("a.jpg", q, r)] * 2, challenge="speed")
    assert not (tmp_path / "s.csv").exists()


# --- layouts -----------------------------------------------------------------------


@pytest.mark.parametrize("layout", ["speed", "speedplus"])
def test_dataset_open_example(tmp_path: Path, layout) -> None:
    root = write_example_dataset(
        tmp_path / layout, layout=layout, n_train=2, n_test=1, size=(160, 100)
    )
    ds = Dataset.open(root)
    assert ds.layout == layout and detect_layout(root) == layout
    assert ds.camera.size == (160, 100)
    base = Camera.speed() if layout == "speed" else Camera.speedplus()
    assert ds.camera.fx == pytest.approx(base.fx / 12) and ds.camera.dist == base.dist
    train = ds.split("train")
    assert len(train) == 2 and all(lb.has_pose for lb in train.labels)
    img = cv2.imread(str(train.image_path(train.labels[0])), cv2.IMREAD_UNCHANGED)
    assert img.shape == (100, 160) and img.dtype == np.uint8
    mask = train.mask_path(train.labels[0])
    assert mask is not None and mask.is_file()
    if layout == "speed":
        assert ds.split_names() == ["train", "test"]
        assert (
            train.label_file == root / "train.json" and train.image_dir == root / "images" / "train"
        )
        assert mask.parent == root / "masks" / "train"
    else:
        assert ds.split_names() == ["synthetic/train", "synthetic/validation", "lightbox/test"]
        assert train.name == "synthetic/train"
        assert train.image_dir == root / "synthetic" / "images"
        assert ds.split("validation").name == ds.split("val").name == "synthetic/validation"
        assert ds.split("lightbox").name == "lightbox/test"
        assert mask.parent == root / "synthetic" / "masks"
    assert ds.split(ds.split_names()[-1]).labels[0].q is None  # test split: no poses


def test_published_speed_layout_without_camera_json(tmp_path: Path) -> None:
    """No camera.json: the SPEED camera, scaled to the images' size."""
    lb = [Label("img000001.jpg", np.array([1.0, 0, 0, 0]), np.array([0, 0, 10.0]))]
    p = write_split(tmp_path, "speed", "train", lb)
    write_split(tmp_path, "speed", "real_test", [Label("img000002.jpg")])
    cv2.imwrite(str(p.image_dir / "img000001.jpg"), np.zeros((300, 480), np.uint8))
    ds = Dataset.open(tmp_path)
    assert ds.layout == "speed" and ds.split_names() == ["train", "real_test"]
    assert ds.camera == Camera.speed().scaled(480, 300)
    with pytest.raises(
        SatposeError, match=r"split 'validation' not found \(available: train, real_test\)"
    ):
        ds.split("validation")


def test_speedplus_layout_camera_json_and_extra_domain(tmp_path: Path) -> None:
    write_camera(tmp_path, Camera.speedplus())
    for split in ("synthetic/train", "synthetic/validation", "sunlamp/test", "earth/train"):
        write_split(tmp_path, "speedplus", split, [Label("a.jpg")])
    ds = Dataset.open(tmp_path)
    assert ds.layout == "speedplus" and ds.camera == Camera.speedplus()
    assert ds.split_names() == [
        "synthetic/train",
        "synthetic/validation",
        "sunlamp/test",
        "earth/train",
    ]
    with pytest.raises(SatposeError, match="ambiguous"):
        ds.split("train")  # synthetic/train and earth/train
    assert ds.split("earth").name == "earth/train"
    assert (
        split_paths(tmp_path, "speedplus", "earth/train").mask_dir == tmp_path / "earth" / "masks"
    )


def test_unsafe_filenames_are_refused_by_image_path(tmp_path: Path) -> None:
    write_split(tmp_path, "speed", "train", [Label("../../etc/passwd"), Label("/abs.jpg")])
    split = Dataset.open(tmp_path).split("train")
    for lb in split.labels:
        with pytest.raises(SatposeError, match="in filename"):
            split.image_path(lb)


@pytest.mark.parametrize("make", ["missing", "file", "empty", "nested"])
def test_not_a_dataset(tmp_path: Path, make) -> None:
    root = tmp_path / "x"
    if make == "file":
        root.write_text("hi")
    elif make == "empty":
        root.mkdir()
    elif make == "nested":  # a SPEED dataset one level down is not a SPEED+ domain
        write_example_dataset(root / "inner", n_train=1, n_test=1, size=(160, 100))
    with pytest.raises(SatposeError) as e:
        Dataset.open(root)
    assert str(e.value).startswith(str(root)) and "\n" not in str(e.value)


def test_split_paths_refuse_bad_names(tmp_path: Path) -> None:
    for layout, bad in [("speed", "a/b"), ("speedplus", "train"), ("speed", "../x")]:
        with pytest.raises(SatposeError):
            split_paths(tmp_path, layout, bad)


def test_example_poses_are_in_frame_and_labels_consistent(tmp_path: Path) -> None:
    from satpose.geometry import project_points
    from satpose.tango import KEYPOINTS

    root = write_example_dataset(tmp_path, n_train=4, n_test=1, size=(240, 150), seed=1)
    ds = Dataset.open(root)
    for lb in ds.split("train").labels:
        assert 3.0 <= np.linalg.norm(lb.r) <= 40.0
        assert math.isclose(np.linalg.norm(lb.q), 1.0, rel_tol=1e-12)
        uv = project_points(KEYPOINTS, lb.q, lb.r, ds.camera)
        assert np.allclose(uv, lb.extra["keypoints"])
        x0, y0, x1, y1 = lb.extra["bbox"]
        assert -0.5 <= x0 < x1 <= 239.5 and -0.5 <= y0 < y1 <= 149.5
        mask = cv2.imread(str(root / lb.extra["mask"]), cv2.IMREAD_GRAYSCALE)
        ys, xs = np.nonzero(mask)  # the box is the outer edges of the mask's pixels
        assert [xs.min() - 0.5, ys.min() - 0.5, xs.max() + 0.5, ys.max() + 0.5] == [x0, y0, x1, y1]


@pytest.mark.parametrize(
    ("name", "unsafe"),
    [
        ("img000001.jpg", False),
        ("sub/img..1.jpg", False),
        ("..", True),
        ("a/../../b.jpg", True),
        ("a\\..\\b.jpg", True),
        ("/abs.jpg", True),
        ("\\\\server\\x.jpg", True),
        ("C:\\x.jpg", True),
    ],
)
def test_unsafe_filename(name, unsafe) -> None:
    from satpose.data.layout import unsafe_filename

    assert (unsafe_filename(name) is not None) == unsafe


def test_written_files_are_strict_json_with_usual_permissions(tmp_path: Path) -> None:
    import os

    extra = {"keypoints": np.array([[1.5, np.nan], [np.inf, 2.0]]), "distance": np.float32(2.5)}
    f = tmp_path / "train.json"
    write_labels(f, [Label("a.jpg", np.array([1.0, 0, 0, 0]), None, extra)], layout="speed")
    d = json.loads(f.read_text(), parse_constant=lambda c: pytest.fail(f"non-standard {c}"))
    assert d[0]["keypoints"] == [[1.5, None], [None, 2.0]] and d[0]["distance"] == 2.5
    umask = os.umask(0)
    os.umask(umask)
    assert f.stat().st_mode & 0o777 == 0o666 & ~umask
    for q, r in [(np.array([np.nan, 0, 0, 1.0]), None), (None, np.array([0, 0, np.inf]))]:
        with pytest.raises(SatposeError, match="a.jpg: .* is not finite"):
            write_labels(f, [Label("a.jpg", q, r)], layout="speedplus")
