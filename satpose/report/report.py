"""``satpose report``: a self-contained HTML report (and a Markdown twin) of one run.

Built only from the run folder's files (docs/architecture.md; for a shipped model the
results in ``NAME-eval/``, for an export folder its own ``eval/``): ``eval/<split>/
per_image.csv`` and ``metrics.json``, ``history.csv``, ``dataset.json`` (for the gallery
images) and, when the run came from ``satpose tune``, the study folder's ``trials.csv``,
``results.json`` and plots. The HTML embeds every image as base64 PNG, so it opens
offline as one file; the Markdown refers to the PNGs written beside it.
"""

from __future__ import annotations

import datetime as _dt
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from satpose.errors import SatposeError
from satpose.fileio import atomic_write_bytes, read_json
from satpose.metrics import PerImage, summarize, table2_text
from satpose.report.inputs import eval_dir, find_study, image_source
from satpose.report.render import Section, render_html, render_markdown
from satpose.report.sections import (
    figure_sections,
    gallery_section,
    groups_section,
    table2_section,
    training_section,
    tuning_section,
)
from satpose.spacecraft import read_spacecraft

__all__ = ["ReportFiles", "build_report", "run_metrics", "table2_text"]

FIG_DIR = "figures"  # beside report.md, holding every image as <name>.png


@dataclass(frozen=True)
class ReportFiles:
    html: Path
    markdown: Path
    metrics: dict


def run_metrics(ed: Path, table: PerImage) -> dict[str, Any]:
    """``metrics.json`` of the evaluated split; without it, the same summary computed
    from its rows (a non-finite pose leaves the pose statistics empty, as there)."""
    if (ed / "metrics.json").is_file():
        return read_json(ed / "metrics.json")
    metrics = summarize(table)
    del metrics["split"], metrics["dataset"]  # not known from the rows
    return metrics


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
    one evaluated split of ``run``: a run folder, an export folder or a shipped model's
    name (its results in ``NAME-eval/``, its report by default in ``NAME-report/``);
    default folder ``run/report``."""
    from satpose.inference.load import resolve_model

    source = resolve_model(run, results=True)
    run = source.folder
    say = progress or (lambda _msg: None)
    root = source.eval_root
    ed = eval_dir(run, split, root=root, model=source.given)
    split_name = ed.relative_to(root).as_posix()
    table = PerImage.read(ed / "per_image.csv")
    if len(table) == 0:
        raise SatposeError(f"{ed / 'per_image.csv'}: no rows")
    metrics = run_metrics(ed, table)
    out_dir = Path(out) if out is not None else source.report_dir

    say("figures")
    groups = groups_section(metrics)
    sections = [table2_section(metrics), *([groups] if groups else []), *figure_sections(table)]
    say("gallery")
    evaluated = metrics.get("dataset") if isinstance(metrics.get("dataset"), str) else None
    shown_split = metrics.get("split", split_name)
    locate, camera = image_source(run, shown_split, Path(data) if data else None, evaluated)
    sections.append(gallery_section(table, locate, camera, read_spacecraft(run)))
    tr = training_section(run)
    if tr is not None:
        sections.append(tr)
    st = find_study(run, Path(study) if study else None)
    if st is not None:
        say("tuning results")
        sections.append(tuning_section(st, run))

    title = f"satpose report: {run.resolve().name}"
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    dataset = metrics.get("dataset", "the evaluated dataset")
    meta = f"split {shown_split} of {dataset}, {len(table)} images; generated {now}"
    say("writing")
    return _write(out_dir, title, meta, sections, metrics)


def _write(
    out_dir: Path, title: str, meta: str, sections: list[Section], metrics: dict
) -> ReportFiles:
    for s in sections:
        for name, png, _ in s.images:
            atomic_write_bytes(out_dir / FIG_DIR / f"{name}.png", png)
    html_path, md_path = out_dir / "report.html", out_dir / "report.md"
    atomic_write_bytes(html_path, render_html(title, meta, sections).encode("utf-8"))
    atomic_write_bytes(md_path, render_markdown(title, meta, sections, FIG_DIR).encode("utf-8"))
    return ReportFiles(html_path, md_path, metrics)
