"""``satpose predict`` on real-world mess: every usable image is predicted, each bad one
is listed (stderr and OUT.json's ``failed``) with its reason, and the exit code says so;
``--strict`` stops at the first one."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")

from satpose.errors import SatposeError  # noqa: E402


def _messy_folder(data: Path, folder: Path) -> tuple[list[str], dict[str, str]]:
    """Good test images plus a garbage JPEG, a truncated JPEG and an image of another
    aspect ratio; returns (good names, bad name -> expected reason)."""
    folder.mkdir()
    good = sorted(p.name for p in (data / "lightbox" / "images").iterdir())
    for name in good:
        shutil.copy(data / "lightbox" / "images" / name, folder / name)
    (folder / "bad.jpg").write_bytes(b"404 page not found\n")
    whole = (folder / good[0]).read_bytes()
    (folder / "cut.jpg").write_bytes(whole[: len(whole) // 2])
    cv2.imwrite(str(folder / "square.png"), np.zeros((80, 80), np.uint8))
    bad = {
        "bad.jpg": "not a JPEG file",
        "cut.jpg": "truncated JPEG",
        "square.png": "not of the camera's aspect ratio",
    }
    return good, bad


def test_predict_writes_every_usable_image_and_lists_the_rest(tiny_run, tmp_path, capsys):
    from satpose.cli import app

    data, run = tiny_run
    good, bad = _messy_folder(data, tmp_path / "images")
    out = tmp_path / "sub"
    code = app(
        ["predict", str(run), str(tmp_path / "images"), "--out", str(out)], standalone_mode=False
    )
    assert code == 1  # some failed
    rows = list(csv.reader((tmp_path / "sub.csv").open()))
    assert [r[0] for r in rows] == good
    doc = json.loads((tmp_path / "sub.json").read_text())
    assert [p["filename"] for p in doc["predictions"]] == good
    failed = {f["filename"]: f for f in doc["failed"]}
    assert set(failed) == set(bad)
    err = capsys.readouterr().err
    for name, reason in bad.items():
        assert reason in failed[name]["reason"]
        assert failed[name]["path"] == str(tmp_path / "images" / name)
        assert f"failed: {tmp_path / 'images' / name}: " in err


def test_predict_all_good_exits_zero_and_strict_stops_at_the_first(tiny_run, tmp_path, capsys):
    from satpose.cli import app

    data, run = tiny_run
    out = tmp_path / "all"
    args = ["predict", str(run), str(data / "lightbox" / "images"), "--out", str(out)]
    assert app(args, standalone_mode=False) in (0, None)
    assert json.loads((tmp_path / "all.json").read_text())["failed"] == []
    assert "predict (" in capsys.readouterr().err  # the progress bar
    assert app([*args, "--no-progress"], standalone_mode=False) in (0, None)
    assert "predict (" not in capsys.readouterr().err

    _messy_folder(data, tmp_path / "images")
    strict = ["predict", str(run), str(tmp_path / "images"), "--out", str(tmp_path / "s")]
    with pytest.raises(SatposeError, match=r"bad\.jpg: not a JPEG file"):
        app([*strict, "--strict"], standalone_mode=False)
    assert not (tmp_path / "s.csv").exists() and not (tmp_path / "s.json").exists()


def test_predict_with_nothing_usable_is_an_error(tiny_run, tmp_path):
    from satpose.inference.predict import predict_files

    _, run = tiny_run
    (tmp_path / "a.jpg").write_bytes(b"garbage")
    (tmp_path / "b.png").write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    with pytest.raises(SatposeError, match="none of the 2 images can be used") as err:
        predict_files(run, [tmp_path / "a.jpg", tmp_path / "b.png"], tmp_path / "o", progress=False)
    assert "a.jpg: not a JPEG" in str(err.value) and "b.png: PNG header is damaged" in str(
        err.value
    )
    assert not (tmp_path / "o.csv").exists()


def test_predictor_without_a_failed_list_raises_on_a_truncated_image(tiny_run, tmp_path):
    from satpose.inference.predict import Predictor

    data, run = tiny_run
    src = sorted((data / "lightbox" / "images").iterdir())[0]
    cut = tmp_path / "cut.jpg"
    cut.write_bytes(src.read_bytes()[:-200])
    pred = Predictor.from_run(run)
    with pytest.raises(SatposeError, match="truncated JPEG"):
        pred.predict_files([src, cut], progress=False)
    failed: list = []
    (one,) = pred.predict_files([src, cut], progress=False, failed=failed)
    assert one.filename == src.name and [f.filename for f in failed] == ["cut.jpg"]
