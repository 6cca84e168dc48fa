"""``satpose evaluate``: score a trained run, a shipped model or an ONNX export on a
labelled split.

Runs the same detector + crop + pose path as ``satpose predict`` on every image,
then the paper's Table II (mean / median IoU, rotation error in degrees,
translation error in metres), the SPEED 2019 and SPEED+ scores and per-image
results, in the layouts of :mod:`satpose.metrics` (``per_image.csv``,
``metrics.json``).

Every image is checked first (headers, end markers, aspect ratio). An image that
cannot be used is a failure, never dropped: its row has no estimate (NaN pose, IoU 0),
so the pose statistics and scores over all images are None (a failure cannot make a
run look better), ``failed`` lists it with its reason, and ``readable`` holds the
summary over the other images. ``strict`` stops instead, listing the bad images.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from satpose.data.images import ImageReadError
from satpose.errors import SatposeError
from satpose.fileio import atomic_write_text

if TYPE_CHECKING:
    from satpose.inference.load import ModelSource

#: Splits tried, in order, when none is named.
DEFAULT_SPLITS = ("test", "synthetic/validation", "validation", "val")


@dataclass
class EvalResult:
    summary: dict[str, Any]
    rows: list[dict[str, Any]]
    out_dir: Path | None
    split: str
    failed: dict[str, str] = field(default_factory=dict)  # filename -> why it failed


def choose_split(ds, split: str | None, domain: str | None) -> str:
    """The split to score: ``split``, else ``<domain>/test``, else the first of
    :data:`DEFAULT_SPLITS` whose labels carry poses."""
    if split is not None:
        return ds.resolve(split if domain is None else f"{domain}/{split}")
    if domain is not None:
        return ds.resolve(f"{domain}/test")
    for name in DEFAULT_SPLITS:
        try:
            full = ds.resolve(name)
        except SatposeError:
            continue
        if any(lb.has_pose for lb in ds.split(full).labels):
            return full
    raise SatposeError(f"{ds.root}: no labelled test or validation split; name one with --split")


def evaluate_run(
    run: str | Path | ModelSource,
    data: Path,
    *,
    split: str | None = None,
    domain: str | None = None,
    hist_match: bool = False,
    out: Path | None = None,
    device: str = "cpu",
    batch_size: int = 16,
    progress: bool = True,
    write: bool = True,
    strict: bool = False,
    tta: bool | None = None,
    overwrite: bool = True,
    first: int | None = None,
) -> EvalResult:
    """Score ``run`` (a run folder, a shipped model's name or an export folder, resolved
    once: :func:`~satpose.inference.load.load_pipeline`) on a split of dataset ``data``;
    writes ``per_image.csv`` and ``metrics.json`` under ``out`` (default
    ``RUN/eval/<split>/``, for a shipped model ``NAME-eval/<split>/``). Unusable images
    are failures (see the module docstring); ``strict`` makes them a SatposeError.
    ``tta`` turns test-time augmentation on or off (None: the run's settings). Without
    ``overwrite``, a folder that already holds a result is a SatposeError, raised
    before any image is scored (``satpose evaluate`` without ``--overwrite``). A
    dataset of another spacecraft than the model's is a SatposeError naming ``data``.
    ``first``: only the split's first N posed images (in label-file order)."""
    from satpose.data.layout import Dataset
    from satpose.data.validate import check_images, describe_problems
    from satpose.inference.load import load_pipeline, resolve_model
    from satpose.metrics import write_per_image_csv
    from satpose.spacecraft import check_same_spacecraft, read_spacecraft

    source, data = resolve_model(run), Path(data)
    ds = Dataset.open(data)
    check_same_spacecraft(read_spacecraft(source.folder), ds.spacecraft, what=str(data))
    name = choose_split(ds, split, domain)
    out_dir = Path(out) if out is not None else source.eval_root / name.replace("/", "_")
    if write and not overwrite:
        refuse_overwrite(out_dir, given=out is not None)
    sp = ds.split(name)
    if first is not None and first < 1:
        raise SatposeError(f"first: {first} images; give 1 or more")
    labels = [lb for lb in sp.labels if lb.has_pose][:first]
    if not labels:
        raise SatposeError(f"{sp.label_file}: no poses to score against")
    path_of = {str(sp.image_path(lb)): lb.filename for lb in labels}
    problems = check_images(path_of, ds.camera)  # every image, before the first step
    if problems and strict:
        raise SatposeError(
            f"{sp.label_file}: {len(problems)} of {len(labels)} images cannot be used:\n"
            f"{describe_problems(problems)}"
        )
    failed = {path_of[p.file]: p.reason for p in problems}
    loaded = load_pipeline(source, device=device, hist_match=hist_match, tta=tta)
    summary, rows = _score(
        loaded.pipeline, labels, sp, ds.camera, loaded.matcher, failed, path_of, strict=strict,
        device=device, batch_size=batch_size, progress=progress, desc=f"evaluate {name}",
    )  # fmt: skip
    summary["split"], summary["dataset"] = name, str(data)
    summary["hist_match"] = bool(hist_match)
    if first is not None:
        summary["first"] = int(first)
    if not write:
        return EvalResult(summary, rows, None, name, failed)
    write_per_image_csv(out_dir / "per_image.csv", rows)
    atomic_write_text(out_dir / "metrics.json", json.dumps(summary, indent=2) + "\n")
    return EvalResult(summary, rows, out_dir, name, failed)


#: The files of one evaluated split.
RESULT_FILES = ("metrics.json", "per_image.csv")


def refuse_overwrite(out_dir: Path, *, given: bool) -> None:
    """A one-line SatposeError when ``out_dir`` holds a result of an earlier evaluation
    (``given``: the folder was named with ``--out``)."""
    held = [f for f in RESULT_FILES if (out_dir / f).is_file()]
    if held:
        other = "another --out DIR" if given else "--out DIR"
        raise SatposeError(
            f"{out_dir}: holds an earlier result ({', '.join(held)}); give {other} to keep "
            "it, or --overwrite to replace it"
        )


def _score(
    pipe, labels, split, camera, matcher, failed, path_of, *, strict, device, **kw
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """:func:`~satpose.evaluation.evaluator.evaluate_labels` on the usable images; an
    image that fails to decode despite a sound header joins ``failed`` (and the rest is
    scored again). Then the failures' rows and the summary over all images."""
    from satpose.evaluation.evaluator import evaluate_labels

    while True:
        good = [lb for lb in labels if lb.filename not in failed]
        if not good:
            shown = "\n".join(f"  {name}: {why}" for name, why in list(failed.items())[:20])
            raise SatposeError(f"{split.label_file}: no image can be used:\n{shown}")
        try:
            summary, rows = evaluate_labels(pipe, good, split, camera, None, device, matcher, **kw)
        except ImageReadError as e:
            if strict or e.path not in path_of:
                raise
            failed[path_of[e.path]] = e.reason
            continue
        break
    summary["n_failed"] = len(failed)
    summary["failed"] = [{"filename": k, "reason": v} for k, v in failed.items()]
    if failed:
        body = pipe.settings.spacecraft.keypoints
        summary, rows = _with_failures(summary, rows, labels, failed, camera, body)
    return summary, rows


def _with_failures(
    summary: dict[str, Any], rows: list[dict[str, Any]], labels, failed, camera, body=None
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Rows without estimates for the failed images, in label order, and the summary
    over all images; ``readable`` keeps the summary over the usable ones."""
    import numpy as np

    from satpose.data.boxes import label_box_at
    from satpose.metrics import per_image_table, summarize

    bad = [lb for lb in labels if lb.filename in failed]
    n = len(bad)
    missing = per_image_table(
        [lb.filename for lb in bad],
        np.full((n, 4), np.nan),
        np.full((n, 3), np.nan),
        np.stack([lb.q for lb in bad]),
        np.stack([lb.r for lb in bad]),
        np.full((n, 4), np.nan),
        np.stack([label_box_at(lb, camera, camera.size, body) for lb in bad]),
    )
    by_name = {r["filename"]: r for r in [*rows, *missing]}
    all_rows = [by_name[lb.filename] for lb in labels]
    readable = {k: v for k, v in summary.items() if k not in ("n_failed", "failed")}
    whole = summarize(all_rows)
    out = {**summary, **whole}
    if summary.get("mean_iou_coarse") is not None:
        # a failure's coarse box is missing too: IoU 0 where the image has a true box
        with_box = [np.isfinite(r["iou"]) for r in rows], [np.isfinite(r["iou"]) for r in missing]
        m, k = sum(with_box[0]), sum(with_box[1])
        out["mean_iou_coarse"] = summary["mean_iou_coarse"] * m / (m + k)
        if summary.get("pose_box") is not None:
            # the same for the pose's boxes; their median is unknown from the
            # readable images' statistics alone
            pb = summary["pose_box"]
            out["pose_box"] = pb | {
                "mean_iou": pb["mean_iou"] * m / (m + k),
                "median_iou": None,
                "share_iou_under_half": (pb["share_iou_under_half"] * m + k) / (m + k),
            }
    if "methods" in summary:
        # every method's pose is missing on a failed image, and its box is the shared
        # one: each method's summary over all images is the same as the pipeline's
        out["methods"] = {name: dict(whole) for name in summary["methods"]}
    out["readable"] = readable
    return out, all_rows
