"""The sections of a run's report: Table II beside the paper, the paper's figures, the
gallery of overlays, training curves and tuning results."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from satpose.fileio import read_json
from satpose.metrics import (
    PAPER_TABLE2,
    SIZE_CLASSES,
    TABLE2_HEADER,
    PerImage,
    format_number,
    method_entries,
    table2_rows,
)
from satpose.metrics.table2 import GROUP_COLUMNS, SCORE_DECIMALS, group_rows
from satpose.report import figures as F
from satpose.report.inputs import Locate, read_csv_table, read_history
from satpose.report.render import RUN_ROW, Section

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from satpose.geometry import Camera

GALLERY_SIDE = 640  # px, longest side of a gallery image (the image is resized, then drawn on)

#: Each figure section: (name, title, caption, figure of a per-image table).
FIGURES: tuple[tuple[str, str, str, Callable[[PerImage], Figure]], ...] = (
    (
        "fig09_head_position",
        "Fig. 9: head position over samples",
        "Fig. 9: true (solid) and estimated (dashed) position of the top-face centre "
        "in the camera frame, per axis.",
        lambda t: F.fig_position_over_samples(
            t, F.HEAD_POINT_BODY, "Head (top-face centre) position over samples"
        ),
    ),
    (
        "fig10_tail_position",
        "Fig. 10: tail position over samples",
        "Fig. 10: true (solid) and estimated (dashed) position of the body origin "
        "(the translation r), per axis.",
        lambda t: F.fig_position_over_samples(t, None, "Tail (body origin) position over samples"),
    ),
    (
        "fig11_position_error",
        "Fig. 11: position error",
        "Fig. 11: position error r_est - r_gt per axis.",
        F.fig_position_error,
    ),
    (
        "fig12_attitude_error",
        "Fig. 12: attitude error over samples",
        "Fig. 12: attitude error 2 arccos|<q_est, q_gt>| over samples.",
        F.fig_attitude_error,
    ),
    (
        "fig13_errors_vs_distance",
        "Fig. 13: SPEED score and errors over distance",
        "Fig. 13: SPEED score, translation and rotation error against true distance, "
        "per distance bin: mean, 1-sigma band and full range.",
        F.fig_errors_vs_distance,
    ),
    (
        "fig14_relative_distance_error",
        "Fig. 14: relative distance error over mean true distance",
        "Fig. 14: relative distance error ||r_est - r_gt|| / ||r_gt|| against mean true "
        "distance (log axes).",
        F.fig_relative_distance_error,
    ),
    (
        "fig15_relative_attitude_error",
        "Fig. 15: relative attitude error over mean true distance",
        "Fig. 15: error of the attitude relative to the camera against mean true distance.",
        F.fig_relative_attitude_error,
    ),
    ("histograms", "Error histograms", "Error histograms (red: median).", F.fig_histograms),
)


def table2_section(metrics: dict[str, Any]) -> Section:
    """The run's Table II above the paper's rows, and the scores; one row per pose
    method (dual transformer, keypoints + PnP, fused) when the run has several."""
    ours = [(n, s.get("table2", {})) for n, s in method_entries(metrics, RUN_ROW)]
    rows = table2_rows([*ours, *PAPER_TABLE2.items()])

    def num(key: str) -> str:
        return format_number(metrics.get(key), SCORE_DECIMALS)

    scores = (
        f"SPEED score (mean e_q + relative e_t): **{num('speed_score')}**; "
        f"SPEED+ score (thresholded): **{num('speedplus_score')}**; "
        f"relative translation error mean {num('mean_t_rel')}, "
        f"median {num('median_t_rel')}; n = {metrics.get('n', '-')} images."
    )
    return Section(
        "Table II: detection, orientation and localisation errors",
        scores + " The paper's rows are its published numbers on SPEED, for reference; "
        "they are not comparable unless this run was evaluated on the same data.",
        (TABLE2_HEADER, rows),
    )


def groups_section(metrics: dict[str, Any]) -> Section | None:
    """Table II's IoU (and median errors) by background and by object size; None when
    ``metrics.json`` has no groups (runs evaluated before they were recorded)."""
    rows = group_rows(metrics)
    if not rows:
        return None
    bounds = ", ".join(f"{name} under {hi:g}" for name, hi in SIZE_CLASSES[:-1])
    return Section(
        "Detection by background and by object size",
        "The same images as Table II, grouped: by the background each label records "
        "(black sky or the Earth) and by the true box's larger side as a share of the "
        f"image width ({bounds}, {SIZE_CLASSES[-1][0]} above). IoU < 0.5: the share of "
        "images whose box is that far off.",
        (("Images", *(h for h, _, _ in GROUP_COLUMNS)), rows),
    )


def figure_sections(t: PerImage) -> list[Section]:
    """One section per figure of :data:`FIGURES`."""
    return [
        Section(title, images=[(name, F.png_bytes(make(t)), caption)])
        for name, title, caption, make in FIGURES
    ]


def gallery_picks(score: np.ndarray) -> list[tuple[str, int]]:
    """Indices of the best, median and worst images by SPEED score (NaN scores ignored)."""
    ok = np.flatnonzero(np.isfinite(score))
    if ok.size == 0:
        return []
    order = ok[np.argsort(score[ok], kind="stable")]
    picks = [
        ("best", int(order[0])),
        ("median", int(order[(order.size - 1) // 2])),
        ("worst", int(order[-1])),
    ]
    seen: set[int] = set()
    return [(k, i) for k, i in picks if not (i in seen or seen.add(i))]


def _overlay_png(
    img: np.ndarray, camera: Camera, t: PerImage, i: int, spacecraft=None
) -> bytes | None:
    """Image ``i`` resized to the gallery's size with both poses drawn, as PNG."""
    import cv2

    from satpose.report.overlay import Pose, draw_overlay

    # boxes are in pixels of the dataset image; the camera is rescaled by draw_pose
    h0, w0 = img.shape[:2]
    s = GALLERY_SIDE / max(h0, w0)
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    img = cv2.resize(img, None, fx=s, fy=s, interpolation=interp)
    sx, sy = img.shape[1] / w0, img.shape[0] / h0
    scale_box = np.array([sx, sy, sx, sy])
    over = draw_overlay(
        img,
        camera,
        Pose(t.block("q_gt")[i], t.block("r_gt")[i], t.block("box_gt")[i] * scale_box),
        Pose(t.block("q_est")[i], t.block("r_est")[i], t.block("box_est")[i] * scale_box),
        spacecraft=spacecraft,
    )
    ok, png = cv2.imencode(".png", over)
    return png.tobytes() if ok else None


def gallery_section(
    t: PerImage, locate: Locate | None, camera: Camera | None, spacecraft=None
) -> Section:
    """The best, median and worst images with the true and estimated pose of the
    ``spacecraft`` (default Tango) drawn."""
    import cv2

    sec = Section("Gallery: best, median and worst images by SPEED score")
    if locate is None or camera is None:
        sec.text = "The dataset images were not found (pass --data ROOT to draw the gallery)."
        return sec
    sec.text = "Green: true pose and box; orange: estimate. Wireframe, body axes x/y/z, box."
    names = t.filename
    for kind, i in gallery_picks(t["score_speed"]):
        path = locate(names[i])
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path is not None else None
        if img is None:
            sec.text += f" {names[i]}: image not readable."
            continue
        png = _overlay_png(img, camera, t, i, spacecraft)
        if png is not None:
            cap = (
                f"{kind}: {names[i]}, score {t['score_speed'][i]:.4f}, "
                f"e_R {t['e_rot_deg'][i]:.3f} deg, e_T {t['e_t_m'][i]:.4f} m, "
                f"distance {t['distance_m'][i]:.2f} m, IoU {format_number(t['iou'][i], 3)}"
            )
            sec.images.append((f"gallery_{kind}", png, cap))
    return sec


def training_section(run: Path) -> Section | None:
    """Training curves from ``history.csv``; None without the file."""
    path = run / "history.csv"
    if not path.is_file():
        return None
    hist = read_history(path)
    if not hist:
        return Section("Training curves", f"{path.name} has no numeric rows.")
    png = F.png_bytes(F.fig_training_curves(hist))
    return Section("Training curves", images=[("training_curves", png, "From history.csv.")])


def tuning_section(study: Path, run: Path | None = None) -> Section:
    """The study's trials table, best observed and GP stable optimum (results.json) and
    its plots (history.png, posterior_*.png), as written by ``satpose tune``, and the
    samplers' comparison.png when the folder above the study has one."""
    sec = Section(f"Tuning results (study {study.name})")
    texts = []
    if run is not None and run.parent.name == "trials" and run.parent.parent == study:
        texts.append(f"This run is trial {run.name} of the study.")
    res = study / "results.json"
    if res.is_file():
        r = read_json(res)
        if r.get("trials"):
            texts.append(f"Trials: {json.dumps(r['trials'], sort_keys=True)}.")
        for key, name in (("best_observed", "Best observed"),
                          ("stable_optimum", "GP stable optimum"),
                          ("best_params", "Best parameters")):  # fmt: skip
            if r.get(key):
                texts.append(f"{name}: {json.dumps(r[key], sort_keys=True, default=str)}.")
    sec.text = " ".join(texts)
    if (study / "trials.csv").is_file():
        sec.table = read_csv_table(study / "trials.csv", max_rows=500)
    # beside the study, the samplers' comparison of bench/bench_tune_study.py
    comparison = study.parent / "comparison.png"
    for p in [study / "history.png", *sorted(study.glob("posterior_*.png")), comparison]:
        if p.is_file():
            sec.images.append((f"tune_{p.stem}", p.read_bytes(), p.name))
    return sec
