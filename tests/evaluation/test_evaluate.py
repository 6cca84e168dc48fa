"""``satpose evaluate``: per_image.csv / metrics.json layouts, numbers that agree with
satpose.metrics on the same arrays, and the CLI's Table II output."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")

from satpose.errors import SatposeError  # noqa: E402
from satpose.metrics import (  # noqa: E402
    PER_IMAGE_COLUMNS,
    PIPELINE_COLUMNS,
    bbox_iou,
    read_per_image_csv,
    rotation_error_deg,
    speed_score,
    translation_error_m,
)

METRICS_KEYS = {
    "n",
    "table2",
    "speed_score",
    "speedplus_score",
    "mean_t_rel",
    "median_t_rel",
    "share_rot_over_90",
    "split",
    "dataset",
}
TABLE2_KEYS = {"mean_iou", "median_iou", "mean_rot_deg", "median_rot_deg", "mean_t_m", "median_t_m"}


@pytest.fixture(scope="module")
def trained(tiny_run):
    return tiny_run


def test_evaluate_writes_documented_layouts(trained, tmp_path):
    from satpose.data.layout import Dataset
    from satpose.evaluation.evaluate import evaluate_run

    data, run = trained
    res = evaluate_run(run, data, split="validation", progress=False)
    assert res.out_dir == run / "eval" / "synthetic_validation"
    header = (res.out_dir / "per_image.csv").read_text().splitlines()[0].split(",")
    assert header == [*PER_IMAGE_COLUMNS, *PIPELINE_COLUMNS]
    metrics = json.loads((res.out_dir / "metrics.json").read_text())
    assert metrics.keys() >= METRICS_KEYS and set(metrics["table2"]) == TABLE2_KEYS
    assert metrics["n"] == 3 and metrics["split"] == "synthetic/validation"
    # each image's method, confidence and flag: the same as the summary's counts
    back = read_per_image_csv(res.out_dir / "per_image.csv")
    methods = [r["method"] for r in back]
    assert {m: methods.count(m) for m in set(methods)} == metrics["method_counts"]
    assert sum(r["flagged"] for r in back) == metrics["n_flagged"]
    assert all(r["flagged"] in (0.0, 1.0) and 0.0 <= r["confidence"] <= 1.0 for r in back)

    # recompute every number from the arrays in the CSV with satpose.metrics
    rows = read_per_image_csv(res.out_dir / "per_image.csv")
    col = lambda *names: np.array([[r[n] for n in names] for r in rows])  # noqa: E731
    q_est, q_gt = (
        col("qw_est", "qx_est", "qy_est", "qz_est"),
        col("qw_gt", "qx_gt", "qy_gt", "qz_gt"),
    )
    r_est, r_gt = col("rx_est", "ry_est", "rz_est"), col("rx_gt", "ry_gt", "rz_gt")
    b_est = col("box_est_x0", "box_est_y0", "box_est_x1", "box_est_y1")
    b_gt = col("box_gt_x0", "box_gt_y0", "box_gt_x1", "box_gt_y1")
    t2 = metrics["table2"]
    assert t2["mean_rot_deg"] == pytest.approx(np.mean(rotation_error_deg(q_est, q_gt)))
    assert t2["median_t_m"] == pytest.approx(np.median(translation_error_m(r_est, r_gt)))
    assert t2["mean_iou"] == pytest.approx(np.mean(bbox_iou(b_est, b_gt)))
    assert metrics["speed_score"] == pytest.approx(speed_score(q_est, r_est, q_gt, r_gt))
    assert metrics["speedplus_score"] == pytest.approx(
        speed_score(q_est, r_est, q_gt, r_gt, apply_thresholds=True)
    )
    # the ground truth in the CSV is the dataset's, in its order
    labels = Dataset.open(data).split("synthetic/validation").labels
    assert [r["filename"] for r in rows] == [lb.filename for lb in labels]
    np.testing.assert_allclose(q_gt, np.stack([lb.q for lb in labels]))
    np.testing.assert_allclose(b_gt, np.stack([lb.extra["bbox"] for lb in labels]))
    assert all(math.isfinite(v) for v in r_est.ravel())

    # --first: the split's first images alone, scored as in the whole split
    part = evaluate_run(run, data, split="validation", progress=False, write=False, first=2)
    assert part.summary["n"] == 2 and part.summary["first"] == 2
    assert [r["filename"] for r in part.rows] == [r["filename"] for r in rows[:2]]
    for a, b in zip(part.rows, rows[:2], strict=True):
        assert float(a["e_rot_deg"]) == pytest.approx(b["e_rot_deg"], abs=1e-6)
    with pytest.raises(SatposeError, match="first: 0"):
        evaluate_run(run, data, split="validation", progress=False, first=0)


def test_evaluate_cli_and_errors(trained, tmp_path, capsys):
    from satpose.cli import app
    from satpose.evaluation.evaluate import evaluate_run

    data, run = trained
    out = tmp_path / "ev"
    app(["evaluate", str(run), str(data), "--hist-match", "--out", str(out)], standalone_mode=False)
    text = capsys.readouterr().out
    assert "Proposed (paper)" in text and "SPEED score" in text and "satpose" in text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["hist_match"] is True and metrics["split"] == "synthetic/validation"
    assert "first" not in metrics
    args = ["evaluate", str(run), str(data), "--first", "1", "--out", str(tmp_path / "e1")]
    app([*args, "--no-progress"], standalone_mode=False)
    assert json.loads((tmp_path / "e1" / "metrics.json").read_text())["n"] == 1
    assert "evaluate" not in capsys.readouterr().err  # no progress bar
    with pytest.raises(SatposeError, match="no poses"):
        evaluate_run(run, data, domain="lightbox", progress=False)  # unlabelled test split
    with pytest.raises(SatposeError, match="not found"):
        evaluate_run(run, data, split="nope", progress=False)
    (run / "pose.safetensors").rename(run / "pose.bak")
    try:
        with pytest.raises(SatposeError, match="pose.safetensors"):
            evaluate_run(run, data, progress=False)
    finally:
        (run / "pose.bak").rename(run / "pose.safetensors")


def test_one_evaluator_for_training_networks_and_pipelines(trained):
    """Training's validation passes the networks being trained, ``satpose evaluate`` a
    run's pipeline: the same evaluator, the same numbers; the networks' modes are put
    back afterwards."""
    from satpose.config import load_config
    from satpose.data.layout import Dataset
    from satpose.evaluation import evaluate_labels
    from satpose.evaluation.evaluate import evaluate_run
    from satpose.inference.torch_backend import load_networks, torch_pipeline
    from satpose.metrics import bbox_iou

    data, run = trained
    cfg = load_config(run / "config.yaml")
    det, pose = load_networks(run, cfg, "cpu")
    det.train()
    ds = Dataset.open(data)
    sp = ds.split("synthetic/validation")
    labels = [lb for lb in sp.labels if lb.has_pose]
    summ, rows = evaluate_labels((det, pose), labels, sp, ds.camera, cfg, "cpu")
    assert det.training and not pose.training
    ref = evaluate_run(run, data, split="validation", progress=False, write=False)
    for key in ("speed_score", "speedplus_score", "median_t_rel"):
        assert summ[key] == pytest.approx(ref.summary[key], rel=1e-6), key
    assert summ["table2"] == pytest.approx(ref.summary["table2"], rel=1e-6)
    assert [r["filename"] for r in rows] == [lb.filename for lb in labels]
    # the coarse pass's IoU, from the coarse boxes of the same pipeline
    det.eval()
    res = torch_pipeline(det, pose, cfg).infer(
        [cv2.imread(str(sp.image_path(lb)), cv2.IMREAD_GRAYSCALE) for lb in labels], ds.camera
    )
    gt = np.stack([lb.extra["bbox"] for lb in labels])
    assert summ["mean_iou_coarse"] == pytest.approx(float(np.mean(bbox_iou(res["box_coarse"], gt))))
    assert summ["mean_ms_per_image"] > 0


def test_keypoint_method_row_is_over_the_images_with_a_pose():
    import numpy as np

    from satpose.evaluation.evaluator import _method_summary
    from satpose.geometry import quat_from_axis_angle
    from satpose.metrics.table2 import method_entries

    n = 4
    q_gt = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    r_gt = np.tile([0.0, 0.0, 10.0], (n, 1))
    # errors of 2, 4, 6 deg about x, and no pose on the last image
    q = np.stack([quat_from_axis_angle(np.array([1.0, 0, 0]), np.radians(d)) for d in (2, 4, 6, 0)])
    r = r_gt.copy()
    q[3], r[3] = np.nan, np.nan
    box = np.tile([10.0, 10.0, 50.0, 50.0], (n, 1))
    names = [f"img{i}.jpg" for i in range(n)]
    poses = [(q[:2], r[:2]), (q[2:], r[2:])]  # two chunks, as the evaluator collects them
    kp = _method_summary("keypoints", poses, names, q_gt, r_gt, box, box)
    assert (kp["n_found"], kp["n_images"]) == (3, 4)
    assert abs(kp["table2"]["median_rot_deg"] - 4.0) < 1e-6
    # any other method with a missing pose has no pose statistics (a broken model)
    tr = _method_summary("transformer", poses, names, q_gt, r_gt, box, box)
    assert tr["table2"]["median_rot_deg"] is None and "n_found" not in tr
    rows = method_entries({"methods": {"transformer": tr, "keypoints": kp}})
    assert [name for name, _ in rows] == [
        "satpose dual transformer",
        "satpose keypoints + PnP (3 of 4 images)",
    ]


def test_pose_box_summary_by_hand():
    """The pose's box where there is one, the detector's elsewhere; images without a
    true box left out; None without any pose box."""
    import numpy as np

    from satpose.evaluation.evaluator import pose_box_summary

    gt = np.array([[0.0, 0.0, 10.0, 10.0]] * 3 + [[np.nan] * 4])
    det = np.array([[0.0, 0.0, 5.0, 10.0], [0.0, 0.0, 10.0, 10.0], [0.0, 0.0, 10.0, 10.0]] * 1)
    det = np.vstack([det, det[:1]])
    pose = np.array([[0.0, 0.0, 10.0, 5.0], [np.nan] * 4, [20.0, 20.0, 30.0, 30.0], [0.0] * 4])
    s = pose_box_summary(pose, det, gt)
    # IoUs 0.5 (pose), 1.0 (the detector's: no pose box), 0.0 (pose); the 4th has no truth
    assert s == {"n_pose": 3, "mean_iou": 0.5, "median_iou": 0.5, "share_iou_under_half": 1 / 3}
    assert pose_box_summary(np.full((4, 4), np.nan), det, gt) is None


def test_flag_summary_by_hand():
    """Shares and the counts behind them; a NaN rotation error counts as wrong."""
    from satpose.evaluation.evaluator import flag_summary

    flagged = np.array([True, False, True, False, False, True, False])
    e_rot = np.array([50.0, 12.0, np.nan, 3.0, 10.0, 1.0, 0.5])  # wrong: 0, 1, 2
    s = flag_summary(flagged, e_rot)
    assert s == {
        "target_deg": 10.0,
        "n_wrong": 3,
        "flagged_wrong": 2 / 3,
        "flagged_right": 1 / 4,
        "n_right": 4,
        "n_flagged_wrong": 2,
        "n_flagged_right": 1,
    }
    assert flag_summary(flagged[3:], e_rot[3:])["flagged_wrong"] is None
