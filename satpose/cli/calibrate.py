"""``satpose calibrate``: fit a model's confidence and flag on labelled images."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from satpose.cli.options import BatchSize, Device


def command(
    model: Annotated[
        str, typer.Argument(help="Run folder, shipped model's name, or export folder.")
    ],
    data: Annotated[
        list[Path], typer.Argument(help="Datasets with labelled images (one or more).")
    ],
    split: Annotated[
        str | None, typer.Option(help="Split of each dataset (default: test, else validation).")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Folder for calibration.json (default: the run or export folder; for a "
            "shipped model NAME-calibration/ in the working directory)."
        ),
    ] = None,
    max_false: Annotated[
        float, typer.Option(help="At most this share of right poses flagged.")
    ] = 0.05,
    device: Device = "cpu",
    batch_size: BatchSize = 16,
    progress: Annotated[bool, typer.Option("--progress/--no-progress")] = True,
) -> None:
    """Fit the confidence of MODEL on the labelled images of DATA: a logistic model of
    "rotation error over 10 deg" on the evidence each prediction already has (PnP found
    a pose or not, its reprojection error, the keypoints' confidences, the detector's
    confidence, how far the transformer's and the keypoints-only poses lie from the
    reported one, how well that pose fits the keypoints and the box), with the
    threshold that flags at most --max-false of the right poses. Writes
    calibration.json (and calibration.png, the calibration curve); predict, evaluate
    and export then use it: `confidence` is 1 minus that probability and `flagged`
    marks the poses likely wrong. Calibrate on other images than those you measure on."""
    from satpose.evaluation.calibrate import calibrate

    res = calibrate(
        model, data, split=split, out=out, max_false=max_false, device=device,
        batch_size=batch_size, progress=progress,
    )  # fmt: skip
    cal = res.calibration
    typer.echo(
        f"{res.path}: {cal.n} images, {cal.n_wrong} over {cal.target_deg:g} deg; flagged "
        f"{cal.tpr:.1%} of those and {cal.fpr:.1%} of the others (threshold {cal.threshold:.4f})"
    )
    if cal.cv_tpr is not None:
        typer.echo(
            f"on images it was not fitted on (5-fold cross-validation): {cal.cv_tpr:.1%} and "
            f"{cal.cv_fpr:.1%}, what to expect on new images of these kinds"
        )
    if res.figure is not None:
        typer.echo(f"calibration curve: {res.figure}")
