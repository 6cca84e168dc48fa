"""``satpose evaluate`` with unusable images: each one is a failure counted in the
metrics (no estimate, IoU 0, scores over all images undefined), never dropped; the
readable images are still scored; ``--strict`` stops before the first step."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")

from satpose.errors import SatposeError  # noqa: E402
from satpose.metrics import read_per_image_csv  # noqa: E402

SPLIT = "synthetic/validation"


def _damaged(src: Path, dst: Path) -> tuple[str, str]:
    """The dataset with one validation JPEG truncated and another replaced by a PNG whose
    header and end marker are sound but whose pixels cannot be decoded."""
    from satpose.data.layout import Dataset

    shutil.copytree(src, dst)
    sp = Dataset.open(dst).split(SPLIT)
    cut, broken = sp.labels[0], sp.labels[2]
    data = sp.image_path(cut).read_bytes()
    sp.image_path(cut).write_bytes(data[: len(data) // 2])
    img = (np.random.default_rng(0).random((80, 128)) * 255).astype(np.uint8)
    png = bytearray(cv2.imencode(".png", img)[1].tobytes())
    for i in range(60, len(png) - 40):  # scramble the pixel data, keep IHDR and IEND
        png[i] ^= 0x5A
    sp.image_path(broken).write_bytes(bytes(png))
    return cut.filename, broken.filename


def test_failed_images_count_as_failures_and_never_help(tiny_run, tmp_path):
    from satpose.evaluation.evaluate import evaluate_run

    data, run = tiny_run
    clean = evaluate_run(run, data, split=SPLIT, progress=False, write=False)
    assert clean.failed == {} and clean.summary["n_failed"] == 0
    cut, broken = _damaged(data, tmp_path / "ds")
    res = evaluate_run(run, tmp_path / "ds", split=SPLIT, out=tmp_path / "ev", progress=False)
    assert set(res.failed) == {cut, broken}
    assert "truncated JPEG" in res.failed[cut] and "damaged" in res.failed[broken]
    metrics = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert metrics["n"] == 3 and metrics["n_failed"] == 2
    assert {f["filename"] for f in metrics["failed"]} == {cut, broken}
    # no score over all images: a failure can never make the run look better
    assert metrics["speed_score"] is None and metrics["table2"]["mean_rot_deg"] is None
    rows = read_per_image_csv(tmp_path / "ev" / "per_image.csv")
    assert [r["filename"] for r in rows] == [r["filename"] for r in clean.rows]
    for r in rows:
        if r["filename"] in res.failed:
            assert math.isnan(r["qw_est"]) and r["iou"] == 0.0  # a missed detection
    # the readable image is still scored, as in the clean run; the failures' IoU is 0
    (good,) = [r for r in clean.rows if r["filename"] not in res.failed]
    assert metrics["table2"]["mean_iou"] == pytest.approx(np.mean([r["iou"] for r in rows]))
    assert metrics["table2"]["mean_iou"] == pytest.approx(good["iou"] / 3, abs=1e-9)
    assert metrics["readable"]["n"] == 1
    assert metrics["readable"]["speed_score"] == pytest.approx(good["score_speed"], rel=1e-5)


def test_evaluate_strict_and_cli_exit_codes(tiny_run, tmp_path, capsys):
    from satpose.cli import app
    from satpose.evaluation.evaluate import evaluate_run

    data, run = tiny_run
    cut, _ = _damaged(data, tmp_path / "ds")
    with pytest.raises(SatposeError, match=rf"1 of 3 images cannot be used:\n.*{cut}: truncated"):
        evaluate_run(run, tmp_path / "ds", split=SPLIT, progress=False, strict=True)
    args = ["evaluate", str(run), str(tmp_path / "ds"), "--split", "validation"]
    code = app([*args, "--out", str(tmp_path / "ev")], standalone_mode=False)
    assert code == 1
    out = capsys.readouterr()
    assert f"failed: {cut}: " in out.err
    assert "2 of 3 images failed and count as missing poses" in out.out
    clean = ["evaluate", str(run), str(data), "--split", "validation", "--out", str(tmp_path / "c")]
    assert app(clean, standalone_mode=False) in (0, None)
