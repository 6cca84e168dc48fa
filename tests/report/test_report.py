"""The run report: figures from per_image.csv, Table II, gallery, tuning, and a render in
headless Chromium that checks every figure decodes."""

from __future__ import annotations

import base64
import csv
import json
import re
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from satpose.data import Label, write_split
from satpose.geometry import Camera, random_quaternions
from satpose.geometry.quaternion import angle_between
from satpose.metrics import PER_IMAGE_COLUMNS, PerImage, per_image_table
from satpose.report import figures as F
from satpose.report.inputs import find_study
from satpose.report.report import build_report, table2_text
from satpose.report.sections import gallery_picks, tuning_section
from satpose.tango import KEYPOINTS

CAM = Camera.speed().scaled(192, 120)


def _box(q, r) -> np.ndarray:
    from satpose.geometry import bbox_of_points, project_points

    return bbox_of_points(project_points(KEYPOINTS, q, r, CAM))


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0, None)
    h = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0, None)
    area = lambda x: (x[:, 2] - x[:, 0]) * (x[:, 3] - x[:, 1])  # noqa: E731
    return w * h / (area(a) + area(b) - w * h)


def make_run(root: Path, n: int = 40, seed: int = 0, study: bool = True) -> Path:
    """A run folder with random poses and estimates: per_image.csv, metrics.json,
    history.csv, dataset.json pointing to a tiny SPEED-layout dataset, a study."""
    rng = np.random.default_rng(seed)
    q_gt = random_quaternions(n, rng)
    dist = rng.uniform(4.0, 20.0, n)
    dirs = np.c_[rng.normal(0, 0.05, (n, 2)), np.ones(n)]
    r_gt = dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * dist[:, None]
    noise = rng.normal(0, 0.02, (n, 4))
    q_est = q_gt + noise
    q_est /= np.linalg.norm(q_est, axis=1, keepdims=True)
    r_est = r_gt + rng.normal(0, 0.05, (n, 3)) * dist[:, None] / 10
    e_q = angle_between(q_est, q_gt)
    e_t = np.linalg.norm(r_est - r_gt, axis=1)
    b_gt, b_est = _box(q_gt, r_gt), _box(q_est, r_est)
    iou = _iou(b_gt, b_est)
    score = e_q + e_t / dist
    run = root / "run"
    ev = run / "eval" / "test"
    ev.mkdir(parents=True)
    with (ev / "per_image.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(PER_IMAGE_COLUMNS)
        for i in range(n):
            w.writerow([f"img{i:03d}.png", *q_gt[i], *r_gt[i], *q_est[i], *r_est[i], *b_gt[i],
                        *b_est[i], iou[i], np.degrees(e_q[i]), e_t[i], e_t[i] / dist[i],
                        score[i], score[i], dist[i]])  # fmt: skip
    metrics = {
        "n": n,
        "table2": {
            "mean_iou": float(iou.mean()),
            "median_iou": float(np.median(iou)),
            "mean_rot_deg": float(np.degrees(e_q).mean()),
            "median_rot_deg": float(np.median(np.degrees(e_q))),
            "mean_t_m": float(e_t.mean()),
            "median_t_m": float(np.median(e_t)),
        },
        "speed_score": float(score.mean()),
        "speedplus_score": float(score.mean()),
        "mean_t_rel": float((e_t / dist).mean()),
        "median_t_rel": float(np.median(e_t / dist)),
        "split": "test",
        "dataset": str(root / "data"),
    }
    (ev / "metrics.json").write_text(json.dumps(metrics))
    with (run / "history.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["epoch", "train_loss", "val_loss", "val_speed_score", "time_s"])
        for k in range(5):
            w.writerow([k, 1.0 / (k + 1), 1.2 / (k + 1), 0.5 / (k + 1), 10 * k])
    data = root / "data"
    labels = [Label(f"img{i:03d}.png", q_gt[i], r_gt[i]) for i in range(n)]
    p = write_split(data, "speed", "test", labels)
    for i in range(n):
        cv2.imwrite(str(p.image_dir / f"img{i:03d}.png"), np.full((120, 192), 40, np.uint8))
    (run / "dataset.json").write_text(
        json.dumps({"path": str(data), "layout": "speed", "camera": CAM.to_dict()})
    )
    if study:
        sd = root / "study"
        sd.mkdir()
        (sd / "trials.csv").write_text("number,value,lr\n0,0.5,0.001\n1,0.4,0.0005\n")
        (sd / "results.json").write_text(json.dumps({"best_params": {"lr": 0.0005}}))
        ok, png = cv2.imencode(".png", np.full((30, 40, 3), 200, np.uint8))
        (sd / "history.png").write_bytes(png.tobytes())
        (sd / "posterior_lr.png").write_bytes(png.tobytes())
        (run / "config.yaml").write_text(f"study_dir: {sd}\n")
    return run


def _images(html_text: str) -> dict[str, bytes]:
    found = re.findall(r'<img alt="([^"]+)" src="data:image/png;base64,([^"]+)"', html_text)
    return {name: base64.b64decode(b64) for name, b64 in found}


#: Table II of the paper (Mean / Median IoU, e_R in deg, e_T in m), as printed there.
PAPER_ROWS = (
    ("SPN", "0.8582", "0.8908", "8.4254", "7.0689", "0.2937", "0.1803"),
    ("HRNet+PE", "0.9534", "0.9634", "0.7277", "0.5214", "0.0359", "0.0147"),
    ("URSONet", "-", "-", "3.1036", "2.6205", "2.1890", "1.2718"),
    ("Proposed (paper)", "0.9610", "0.9727", "0.6812", "0.5027", "0.0320", "0.0144"),
)

EXPECTED = {
    "fig09_head_position", "fig10_tail_position", "fig11_position_error",
    "fig12_attitude_error", "fig13_errors_vs_distance", "fig14_relative_distance_error",
    "fig15_relative_attitude_error", "histograms", "gallery_best", "gallery_median",
    "gallery_worst", "training_curves", "tune_history", "tune_posterior_lr",
}  # fmt: skip


def test_bin_by_distance_hand_computed():
    d = np.array([0.0, 1.0, 2.0, 9.0, 10.0, np.nan])
    v = np.array([1.0, 3.0, 5.0, 2.0, 4.0, 100.0])
    b = F.bin_by_distance(d, v, n_bins=2)  # bins [0, 5), [5, 10]
    np.testing.assert_allclose(b.centre, [1.0, 9.5])
    np.testing.assert_allclose(b.mean, [3.0, 3.0])
    np.testing.assert_allclose(b.std, [np.sqrt(8 / 3), 1.0])
    np.testing.assert_allclose(b.lo, [1.0, 2.0])
    np.testing.assert_allclose(b.hi, [5.0, 4.0])
    assert b.count.tolist() == [3, 2]
    # an empty middle bin is dropped
    assert F.bin_by_distance(d, v, n_bins=3).count.tolist() == [3, 2]


def test_log_band_floor_is_below_the_smallest_shown_value():
    assert F._positive_floor(np.array([0.0, 0.2, np.nan]), np.array([0.5])) == 0.1
    assert F._positive_floor(np.array([0.0])) == 1e-12


def test_gallery_picks_best_median_worst():
    s = np.array([0.5, np.nan, 0.1, 0.9, 0.3])
    assert gallery_picks(s) == [("best", 2), ("median", 4), ("worst", 3)]
    assert gallery_picks(np.array([0.2])) == [("best", 0)]
    assert gallery_picks(np.array([np.nan])) == []


def test_head_point_positions_follow_the_pose():
    q = np.array([[1.0, 0, 0, 0], [0.0, 1.0, 0, 0]])  # identity, 180 deg about x
    r = np.array([[0.0, 0, 10], [1.0, 2, 10]])
    p = F.point_positions(q, r, F.HEAD_POINT_BODY)
    np.testing.assert_allclose(p, [[0, 0, 10.3215], [1, 2, 9.6785]], atol=1e-12)
    q[1] = np.nan  # a diverged estimate has no position, the others keep theirs
    p = F.point_positions(q, r, F.HEAD_POINT_BODY)
    np.testing.assert_allclose(p[0], [0, 0, 10.3215], atol=1e-12)
    assert np.isnan(p[1]).all()


def test_a_bad_or_empty_per_image_table_is_a_one_line_error(tmp_path):
    from satpose.errors import SatposeError

    run = tmp_path / "run"
    p = run / "eval" / "test" / "per_image.csv"
    p.parent.mkdir(parents=True)
    p.write_text("filename,qw_gt\na.png,1\n")
    with pytest.raises(SatposeError, match="per_image.csv: not a per-image table"):
        build_report(run)
    p.write_text(",".join(PER_IMAGE_COLUMNS) + "\n")
    with pytest.raises(SatposeError, match="per_image.csv: no rows"):
        build_report(run)


def _table(n: int = 30) -> PerImage:
    rng = np.random.default_rng(1)
    q = random_quaternions(n, rng)
    r = np.c_[rng.normal(0, 0.5, (n, 2)), rng.uniform(3, 30, n)]
    return PerImage.of(per_image_table([f"{i}.png" for i in range(n)], q, r + 0.1, q, r))


def test_distance_figures_axes_and_titles():
    t = _table()
    (a13, *_), (a14,), (a15,) = (
        f(t).axes
        for f in (F.fig_errors_vs_distance, F.fig_relative_distance_error,
                  F.fig_relative_attitude_error)
    )  # fmt: skip
    assert (a13.get_xscale(), a13.get_yscale(), a13.get_xlabel()) == (
        "linear",
        "log",
        "true distance (m)",
    )
    assert (a14.get_xscale(), a14.get_yscale()) == ("log", "log")
    assert (a15.get_xscale(), a15.get_yscale()) == ("linear", "log")
    assert a14.get_ylabel() == "relative distance error"
    assert a15.get_title() == "Relative attitude error over mean true distance"
    assert a14.get_xlabel() == a15.get_xlabel() == "mean true distance (m)"
    # the mean line is the mean of each distance bin (here every relative error)
    b = F.bin_by_distance(t["distance_m"], t["e_t_rel"], 10)
    np.testing.assert_allclose(a14.lines[0].get_ydata(), b.mean)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    run = make_run(tmp_path_factory.mktemp("report"))
    return run, build_report(run)


def test_report_has_table2_every_figure_and_markdown(built):
    run, files = built
    text = files.html.read_text()
    imgs = _images(text)
    assert set(imgs) == EXPECTED
    for name, png in imgs.items():
        im = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        assert im is not None and im.shape[0] > 10 and im.std() > 0 or name.startswith("tune"), name
    m = json.loads((run / "eval/test/metrics.json").read_text())
    assert f"{m['table2']['mean_rot_deg']:.4f}" in text
    assert f"{m['speed_score']:.5f}" in text
    for row in PAPER_ROWS:
        assert f"<tr><td>{'</td><td>'.join(row)}" in text
    assert 'src="http' not in text and "<link" not in text  # nothing to fetch
    md = files.markdown.read_text()
    for name in EXPECTED:
        assert f"(figures/{name}.png)" in md
        assert (files.markdown.parent / "figures" / f"{name}.png").is_file()
    assert "| This run |" in md
    for row in PAPER_ROWS:
        assert f"| {' | '.join(row)} |" in md


def test_report_from_rows_shows_a_diverged_pose_as_missing(tmp_path):
    run = make_run(tmp_path, n=6, study=False)
    (run / "eval/test/metrics.json").unlink()  # Table II computed from the rows
    csv_path = run / "eval/test/per_image.csv"
    lines = csv_path.read_text().splitlines()
    cells = lines[3].split(",")
    for c in ("qw_est", "qx_est", "qy_est", "qz_est", "e_rot_deg", "score_speed",
              "score_speedplus"):  # fmt: skip
        cells[PER_IMAGE_COLUMNS.index(c)] = ""  # a diverged network's quaternion
    lines[3] = ",".join(cells)
    csv_path.write_text("\n".join(lines) + "\n")
    files = build_report(run, out=tmp_path / "rep")
    md = files.markdown.read_text()
    ours = next(line for line in md.splitlines() if line.startswith("| This run |"))
    cells = [c.strip() for c in ours.strip("|").split("|")]
    assert cells[3:5] == ["-", "-"]  # mean / median rotation error
    assert all(c != "-" for c in cells[1:3] + cells[5:])  # IoU and translation are fine
    assert "SPEED score (mean e_q + relative e_t): **-**" in md
    assert files.metrics["speed_score"] is None
    assert "mean rotation error (deg)" in table2_text(files.metrics)
    assert table2_text(files.metrics).splitlines()[2].split()[-1] == "-"


def test_report_without_images_history_or_study_still_renders(tmp_path):
    run = make_run(tmp_path, n=5, study=False)
    (run / "history.csv").unlink()
    (run / "dataset.json").unlink()
    shutil.rmtree(tmp_path / "data")
    (run / "eval/test/metrics.json").unlink()  # Table II computed from the rows
    files = build_report(run, out=tmp_path / "rep")
    imgs = _images(files.html.read_text())
    assert not any(k.startswith(("gallery", "tune", "training")) for k in imgs)
    assert "fig13_errors_vs_distance" in imgs
    assert "images were not found" in files.html.read_text()


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


_CHECK_SCRIPT = """<script>
window.addEventListener('load', function () {
  var r = Array.prototype.map.call(document.images, function (i) {
    return [i.alt, i.complete, i.naturalWidth, i.naturalHeight];
  });
  var p = document.createElement('pre'); p.id = 'imgcheck';
  p.textContent = JSON.stringify(r); document.body.appendChild(p);
});
</script></body>"""


def test_report_renders_in_headless_chromium(built, tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("chromium not installed (scripts/bootstrap.sh test installs it)")
    _, files = built
    probe = tmp_path / "probe.html"
    probe.write_text(files.html.read_text().replace("</body>", _CHECK_SCRIPT))
    profile = tmp_path / "profile"
    base = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--disable-dev-shm-usage", f"--user-data-dir={profile}",
            "--virtual-time-budget=10000"]  # fmt: skip
    res = subprocess.run([*base, "--dump-dom", probe.as_uri()], capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    m = re.search(r'<pre id="imgcheck">(.*?)</pre>', res.stdout, re.S)
    assert m, res.stderr[-2000:]
    checks = json.loads(m.group(1).replace("&quot;", '"'))
    assert {c[0] for c in checks} == EXPECTED
    bad = [c for c in checks if not (c[1] and c[2] > 0 and c[3] > 0)]
    assert not bad, bad
    # and the page itself paints (a screenshot of the top is not blank)
    shot = tmp_path / "shot.png"
    subprocess.run([*base, f"--screenshot={shot}", "--window-size=1200,1600", files.html.as_uri()],
                   capture_output=True, timeout=120)  # fmt: skip
    img = cv2.imread(str(shot), cv2.IMREAD_GRAYSCALE)
    assert img is not None and img.std() > 5


def test_a_trial_run_finds_its_study_and_shows_the_optimum(tmp_path):
    study = tmp_path / "study"
    run = study / "trials" / "0003"
    run.mkdir(parents=True)
    (study / "trials.csv").write_text("trial,state,optim.lr,score\n3,complete,0.001,0.25\n")
    (study / "results.json").write_text(
        json.dumps({"best_observed": {"trial": 3}, "stable_optimum": {"optim.lr": 0.0012}})
    )
    assert find_study(run) == study
    assert find_study(tmp_path / "elsewhere") is None
    sec = tuning_section(study, run)
    assert "trial 0003" in sec.text and "0.0012" in sec.text
    assert sec.table[0] == ("trial", "state", "optim.lr", "score")
    assert not [n for n, _, _ in sec.images if "comparison" in n]
    (tmp_path / "comparison.png").write_bytes(b"\x89PNG fake")  # the samplers compared
    names = [n for n, _, _ in tuning_section(study, run).images]
    assert names == ["tune_comparison"]


def test_training_curves_leave_out_columns_without_a_finite_value():
    import warnings

    nan = np.nan
    history = {
        "epoch": np.array([-1.0, 0.0, 1.0]),
        "loss": np.array([nan, 0.5, 0.4]),
        "pose_loss": np.array([nan, nan, nan]),  # a detector-only run's
        "val_mean_iou": np.array([0.8, 0.82, 0.85]),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's all-NaN warning would fail here
        fig = F.fig_training_curves(history)
    labels = [
        t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()
    ]
    titles = [ax.get_title() for ax in fig.axes]
    assert labels == ["loss"] and titles == ["losses", "val_mean_iou"]
