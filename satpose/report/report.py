"""``satpose report``: a self-contained HTML report (and a Markdown twin) of one run.

Built only from the run folder's files (docs/architecture.md): ``eval/<split>/
per_image.csv`` and ``metrics.json``, ``history.csv``, ``dataset.json`` (for the gallery
images) and, when the run came from ``satpose tune``, the study folder's ``trials.csv``,
``results.json`` and plots. The HTML embeds every image as base64 PNG, so it opens
offline as one file; the Markdown refers to the PNGs written beside it.
"""

from __future__ import annotations

import base64
import csv
import datetime as _dt
import html
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from satpose.errors import SatposeError
from satpose.fileio import atomic_write_bytes
from satpose.report import figures as F

#: The paper's Table II: mean / median IoU, rotation error (deg), translation error (m).
#: URSONet reports no IoU.
PAPER_TABLE2: dict[str, tuple[float | None, ...]] = {
    "SPN": (0.8582, 0.8908, 8.4254, 7.0689, 0.2937, 0.1803),
    "HRNet+PE": (0.9534, 0.9634, 0.7277, 0.5214, 0.0359, 0.0147),
    "URSONet": (None, None, 3.1036, 2.6205, 2.1890, 1.2718),
    "Proposed (paper)": (0.9610, 0.9727, 0.6812, 0.5027, 0.0320, 0.0144),
}
TABLE2_KEYS = ("mean_iou", "median_iou", "mean_rot_deg", "median_rot_deg", "mean_t_m", "median_t_m")
TABLE2_HEADER = (
    "Method",
    "Mean IoU",
    "Median IoU",
    "Mean e_R (deg)",
    "Median e_R (deg)",
    "Mean e_T (m)",
    "Median e_T (m)",
)
GALLERY_SIDE = 640  # px, longest side of a gallery image (the image is resized, then drawn on)
FIGURE_TITLES = {
    "fig09_head_position": "Fig. 9: head position over samples",
    "fig10_tail_position": "Fig. 10: tail position over samples",
    "fig11_position_error": "Fig. 11: position error",
    "fig12_attitude_error": "Fig. 12: attitude error over samples",
    "fig13_errors_vs_distance": "Fig. 13: SPEED score and errors over distance",
    "fig14_relative_distance_error": "Fig. 14: relative distance error over mean true distance",
    "fig15_relative_attitude_error": "Fig. 15: relative attitude error over mean true distance",
    "histograms": "Error histograms",
}


@dataclass
class Section:
    """One block of the report: a title, optional text, table and images."""

    title: str
    text: str = ""
    table: tuple[tuple[str, ...], list[tuple[str, ...]]] | None = None
    images: list[tuple[str, bytes, str]] = field(default_factory=list)  # (name, png, caption)


@dataclass(frozen=True)
class ReportFiles:
    html: Path
    markdown: Path
    metrics: dict


# ---------------------------------------------------------------------------- inputs


def eval_dir(run: Path, split: str | None) -> Path:
    """``run/eval/<split>`` holding ``per_image.csv``; with no split, the only one (or
    the first of test / validation / val in that order)."""
    base = run / "eval"
    if split is not None:
        d = base / split
        if not (d / "per_image.csv").is_file():
            raise SatposeError(f"{d / 'per_image.csv'}: not found (run `satpose evaluate` first)")
        return d
    found = sorted(p.parent for p in base.rglob("per_image.csv")) if base.is_dir() else []
    if not found:
        raise SatposeError(f"{base}: no evaluated split (run `satpose evaluate {run}` first)")
    if len(found) == 1:
        return found[0]
    for pref in ("test", "validation", "val"):
        for d in found:
            if d.name == pref or d.name.endswith("_" + pref):
                return d
    return found[0]


def read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise SatposeError(f"{path}: cannot read ({e.strerror or e})") from e
    except ValueError as e:
        raise SatposeError(f"{path}: not valid JSON ({e})") from e


def metrics_from_table(t: F.PerImage) -> dict:
    """Table II and scores computed from per-image rows (used when metrics.json is absent)."""

    def stat(f: Callable, v: np.ndarray) -> float:
        v = v[np.isfinite(v)]
        return float(f(v)) if v.size else math.nan

    return {
        "n": len(t),
        "table2": {
            "mean_iou": stat(np.mean, t.iou),
            "median_iou": stat(np.median, t.iou),
            "mean_rot_deg": stat(np.mean, t.e_rot_deg),
            "median_rot_deg": stat(np.median, t.e_rot_deg),
            "mean_t_m": stat(np.mean, t.e_t_m),
            "median_t_m": stat(np.median, t.e_t_m),
        },
        "speed_score": stat(np.mean, t.score_speed),
        "speedplus_score": stat(np.mean, t.score_speedplus),
        "mean_t_rel": stat(np.mean, t.e_t_rel),
        "median_t_rel": stat(np.median, t.e_t_rel),
    }


def find_study(run: Path, explicit: Path | None = None) -> Path | None:
    """The tuning study folder of ``run``: ``explicit`` if given; else a folder named in
    the run's config (``study`` / ``study_dir`` / ``tune.study_dir``), ``run/study``,
    the run itself or its parent when it holds ``trials.csv``; else None."""
    if explicit is not None:
        if not explicit.is_dir():
            raise SatposeError(f"{explicit}: study folder not found")
        return explicit
    candidates: list[Path] = []
    cfg = run / "config.yaml"
    if cfg.is_file():
        try:
            import yaml

            c = yaml.safe_load(cfg.read_text()) or {}
        except (OSError, ValueError):
            c = {}
        if isinstance(c, dict):
            tune = c.get("tune") if isinstance(c.get("tune"), dict) else {}
            for v in (c.get("study"), c.get("study_dir"), tune.get("study_dir"), tune.get("study")):
                if isinstance(v, str) and v:
                    p = Path(v)
                    candidates.append(p if p.is_absolute() else (run / p))
                    candidates.append(p)
    candidates += [run / "study", run, run.parent, run.parent.parent]
    for p in candidates:
        if (p / "trials.csv").is_file():
            return p
    return None


def image_source(run: Path, split: str, data: Path | None, evaluated: str | None = None):
    """(function filename -> image path or None, camera) for the gallery; (None, None)
    when the dataset is not reachable. The dataset is ``data`` if given, else the one
    evaluated (``metrics.json``'s ``dataset``), else the training set (``dataset.json``)."""
    roots: list[Path] = [data] if data is not None else []
    if evaluated:
        roots.append(Path(evaluated))
    ds_json = run / "dataset.json"
    if ds_json.is_file():
        info = read_json(ds_json)
        for key in ("path", "root"):
            if isinstance(info.get(key), str):
                roots.append(Path(info[key]))
    from satpose.data import Dataset

    for root in roots:
        if not root.is_absolute() and not root.exists():
            root = run / root
        if not root.is_dir():
            continue
        try:
            ds = Dataset.open(root)
            sp = ds.split(split)
        except SatposeError:
            continue
        by_name = {lab.filename: lab for lab in sp.labels}

        def locate(filename: str, sp=sp, by_name=by_name) -> Path | None:
            lab = by_name.get(filename)
            if lab is None:
                return None
            p = sp.image_path(lab)
            return p if p.is_file() else None

        return locate, ds.camera
    return None, None


# ---------------------------------------------------------------------------- sections


def _fmt(v: float | None, digits: int = 4) -> str:
    if v is None or not np.isfinite(v):
        return "-"
    return f"{v:.{digits}f}"


def table2_section(metrics: dict) -> Section:
    t2 = metrics.get("table2", {})
    rows = [("This run", *(_fmt(t2.get(k)) for k in TABLE2_KEYS))]
    rows += [(name, *(_fmt(v) for v in vals)) for name, vals in PAPER_TABLE2.items()]
    scores = (
        f"SPEED score (mean e_q + relative e_t): **{_fmt(metrics.get('speed_score'), 5)}**; "
        f"SPEED+ score (thresholded): **{_fmt(metrics.get('speedplus_score'), 5)}**; "
        f"relative translation error mean {_fmt(metrics.get('mean_t_rel'), 5)}, "
        f"median {_fmt(metrics.get('median_t_rel'), 5)}; n = {metrics.get('n', '-')} images."
    )
    return Section(
        "Table II: detection, orientation and localisation errors",
        scores + " The paper's rows are its published numbers on SPEED, for reference; "
        "they are not comparable unless this run was evaluated on the same data.",
        (TABLE2_HEADER, rows),
    )


def figure_sections(t: F.PerImage) -> list[Section]:
    figs = [
        (
            "fig09_head_position",
            F.fig_position_over_samples(
                t, F.HEAD_POINT_BODY, "Head (top-face centre) position over samples"
            ),
            "Fig. 9: true (solid) and estimated (dashed) position of the top-face centre "
            "in the camera frame, per axis.",
        ),
        (
            "fig10_tail_position",
            F.fig_position_over_samples(t, None, "Tail (body origin) position over samples"),
            "Fig. 10: true (solid) and estimated (dashed) position of the body origin "
            "(the translation r), per axis.",
        ),
        (
            "fig11_position_error",
            F.fig_position_error(t),
            "Fig. 11: position error r_est - r_gt per axis.",
        ),
        (
            "fig12_attitude_error",
            F.fig_attitude_error(t),
            "Fig. 12: attitude error 2 arccos|<q_est, q_gt>| over samples.",
        ),
        (
            "fig13_errors_vs_distance",
            F.fig_errors_vs_distance(t),
            "Fig. 13: SPEED score, translation and rotation error against true distance, "
            "per distance bin: mean, 1-sigma band and full range.",
        ),
        (
            "fig14_relative_distance_error",
            F.fig_relative_distance_error(t),
            "Fig. 14: relative distance error ||r_est - r_gt|| / ||r_gt|| against mean true "
            "distance (log axes).",
        ),
        (
            "fig15_relative_attitude_error",
            F.fig_relative_attitude_error(t),
            "Fig. 15: error of the attitude relative to the camera against mean true distance.",
        ),
        ("histograms", F.fig_histograms(t), "Error histograms (red: median)."),
    ]
    return [Section(FIGURE_TITLES[n], images=[(n, F.png_bytes(f), cap)]) for n, f, cap in figs]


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


def gallery_section(t: F.PerImage, locate, camera) -> Section:
    import cv2

    from satpose.report.overlay import Pose, draw_overlay

    sec = Section("Gallery: best, median and worst images by SPEED score")
    if locate is None:
        sec.text = "The dataset images were not found (pass --data ROOT to draw the gallery)."
        return sec
    sec.text = "Green: true pose and box; orange: estimate. Wireframe, body axes x/y/z, box."
    for kind, i in gallery_picks(t.score_speed):
        path = locate(t.filename[i])
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path is not None else None
        if img is None:
            sec.text += f" {t.filename[i]}: image not readable."
            continue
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
            Pose(t.q_gt[i], t.r_gt[i], t.box_gt[i] * scale_box),
            Pose(t.q_est[i], t.r_est[i], t.box_est[i] * scale_box),
        )
        ok, png = cv2.imencode(".png", over)
        if ok:
            cap = (
                f"{kind}: {t.filename[i]}, score {t.score_speed[i]:.4f}, "
                f"e_R {t.e_rot_deg[i]:.3f} deg, e_T {t.e_t_m[i]:.4f} m, "
                f"distance {t.distance_m[i]:.2f} m, IoU {_fmt(t.iou[i], 3)}"
            )
            sec.images.append((f"gallery_{kind}", png.tobytes(), cap))
    return sec


def training_section(run: Path) -> Section | None:
    path = run / "history.csv"
    if not path.is_file():
        return None
    hist = F.read_history(path)
    if not hist:
        return Section("Training curves", f"{path.name} has no numeric rows.")
    png = F.png_bytes(F.fig_training_curves(hist))
    return Section("Training curves", images=[("training_curves", png, "From history.csv.")])


def _read_csv(path: Path, max_rows: int) -> tuple[tuple[str, ...], list[tuple[str, ...]]]:
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return (), []
    header, body = tuple(rows[0]), [tuple(r) for r in rows[1 : 1 + max_rows]]
    return header, body


def tuning_section(study: Path, run: Path | None = None) -> Section:
    """The study's trials table, best observed and GP stable optimum (results.json) and
    its plots (history.png, posterior_*.png), as written by ``satpose tune``."""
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
        sec.table = _read_csv(study / "trials.csv", max_rows=500)
    for p in [study / "history.png", *sorted(study.glob("posterior_*.png"))]:
        if p.is_file():
            sec.images.append((f"tune_{p.stem}", p.read_bytes(), p.name))
    return sec


# ---------------------------------------------------------------------------- writers

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1200px;
margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th:first-child,td:first-child{text-align:left}
tr.run td{font-weight:bold;background:#eef6ee}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.9em;color:#555}.meta{color:#666;font-size:.9em}
.scroll{max-height:30em;overflow:auto}
"""


def _md_inline(text: str) -> str:
    """Markdown's ``**bold**`` to HTML (the only markup the section texts use)."""
    parts = html.escape(text).split("**")
    return "".join(f"<b>{p}</b>" if k % 2 else p for k, p in enumerate(parts))


def render_html(title: str, meta: str, sections: list[Section]) -> str:
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f'<p class="meta">{html.escape(meta)}</p>',
    ]
    for s in sections:
        out.append(f"<h2>{html.escape(s.title)}</h2>")
        if s.text:
            out.append(f"<p>{_md_inline(s.text)}</p>")
        if s.table is not None:
            header, rows = s.table
            wrap = len(rows) > 20
            out.append('<div class="scroll">' if wrap else "<div>")
            out.append("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header))
            for k, row in enumerate(rows):
                cls = ' class="run"' if k == 0 and row and row[0] == "This run" else ""
                out.append(f"<tr{cls}>" + "".join(f"<td>{html.escape(c)}</td>" for c in row))
            out.append("</table></div>")
        for name, png, cap in s.images:
            b64 = base64.b64encode(png).decode("ascii")
            out.append(
                f'<figure id="{html.escape(name)}"><img alt="{html.escape(name)}" '
                f'src="data:image/png;base64,{b64}">'
                f"<figcaption>{html.escape(cap)}</figcaption></figure>"
            )
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def render_markdown(title: str, meta: str, sections: list[Section], fig_dir: str) -> str:
    out = [f"# {title}", "", f"_{meta}_", ""]
    for s in sections:
        out += [f"## {s.title}", ""]
        if s.text:
            out += [s.text, ""]
        if s.table is not None:
            header, rows = s.table
            out.append("| " + " | ".join(header) + " |")
            out.append("|" + "|".join("---" for _ in header) + "|")
            out += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
            out.append("")
        for name, _, cap in s.images:
            out += [f"![{name}]({fig_dir}/{name}.png)", "", f"_{cap}_", ""]
    return "\n".join(out)


def build_report(
    run: str | Path,
    *,
    split: str | None = None,
    out: str | Path | None = None,
    data: str | Path | None = None,
    study: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> ReportFiles:
    """Write ``report.html`` (self-contained) and ``report.md`` (+ ``figures/*.png``) for
    one evaluated split of ``run``; default folder ``run/report``."""
    run = Path(run)
    if not run.is_dir():
        raise SatposeError(f"{run}: run folder not found")
    say = progress or (lambda _msg: None)
    ed = eval_dir(run, split)
    split_name = ed.relative_to(run / "eval").as_posix()
    table = F.PerImage.read(ed / "per_image.csv")
    metrics = (
        read_json(ed / "metrics.json")
        if (ed / "metrics.json").is_file()
        else metrics_from_table(table)
    )
    out_dir = Path(out) if out is not None else run / "report"

    say("figures")
    sections = [table2_section(metrics), *figure_sections(table)]
    say("gallery")
    evaluated = metrics.get("dataset") if isinstance(metrics.get("dataset"), str) else None
    locate, camera = image_source(
        run, metrics.get("split", split_name), Path(data) if data else None, evaluated
    )
    sections.append(gallery_section(table, locate, camera))
    tr = training_section(run)
    if tr is not None:
        sections.append(tr)
    st = find_study(run, Path(study) if study else None)
    if st is not None:
        say("tuning results")
        sections.append(tuning_section(st, run))

    title = f"satpose report: {run.resolve().name}"
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    shown_split = metrics.get("split", split_name)
    dataset = metrics.get("dataset", "the evaluated dataset")
    meta = f"split {shown_split} of {dataset}, {len(table)} images; generated {now}"
    say("writing")
    fig_dir = "figures"
    for s in sections:
        for name, png, _ in s.images:
            atomic_write_bytes(out_dir / fig_dir / f"{name}.png", png)
    html_path, md_path = out_dir / "report.html", out_dir / "report.md"
    atomic_write_bytes(html_path, render_html(title, meta, sections).encode("utf-8"))
    atomic_write_bytes(md_path, render_markdown(title, meta, sections, fig_dir).encode("utf-8"))
    return ReportFiles(html_path, md_path, metrics)


def table2_text(metrics: dict) -> str:
    """Table II of a run as aligned plain text (for the terminal)."""
    t2 = metrics.get("table2", {})
    names = (
        "mean IoU",
        "median IoU",
        "mean rotation error (deg)",
        "median rotation error (deg)",
        "mean translation error (m)",
        "median translation error (m)",
    )
    lines = [f"  {n:<30} {_fmt(t2.get(k)):>10}" for n, k in zip(names, TABLE2_KEYS, strict=True)]
    lines.append(f"  {'SPEED score':<30} {_fmt(metrics.get('speed_score'), 5):>10}")
    lines.append(f"  {'SPEED+ score':<30} {_fmt(metrics.get('speedplus_score'), 5):>10}")
    return "\n".join(lines)
