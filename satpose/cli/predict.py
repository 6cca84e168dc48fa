"""``satpose predict``: poses and boxes of images, as a Kelvins 2019 (or, with
``--domain``, 2021) CSV and a JSON."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from satpose.cli.options import BatchSize, Device, Progress, Strict, Tta


class Domain(StrEnum):
    """The SPEED+ test domains (satpose.data.submission.SPEEDPLUS_DOMAINS)."""

    lightbox = "lightbox"
    sunlamp = "sunlamp"


def command(
    run: Annotated[
        Path,
        typer.Argument(
            help="Run folder from `satpose train`, a shipped model's name (`satpose models`, "
            "e.g. tango-quick), or an export folder from `satpose export` (then runs on "
            "ONNX Runtime, without torch)."
        ),
    ],
    images: Annotated[list[Path], typer.Argument(help="Image files and/or folders of images.")],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output base name: writes OUT.csv and OUT.json.")
    ],
    camera: Annotated[
        str | None,
        typer.Option(help="speed, speedplus or a camera.json (default: the run's camera)."),
    ] = None,
    hist_match: Annotated[
        bool,
        typer.Option("--hist-match/--no-hist-match", help="Match histograms to the training set."),
    ] = False,
    domain: Annotated[
        Domain | None,
        typer.Option(
            help="SPEED+ test domain of the images: OUT.csv then has the Kelvins 2021 "
            "layout (domain, filename, q1..q4, r1..r3); the lightbox and the sunlamp "
            "files joined end to end (cat) are one submission."
        ),
    ] = None,
    device: Device = "cpu",
    batch_size: BatchSize = 16,
    strict: Strict = False,
    tta: Tta = None,
    progress: Progress = True,
) -> None:
    """Predict q (q_vbs2tango) and r (metres) for each image. OUT.csv has the Kelvins
    2019 layout (filename, q1..q4, r1..r3, no header; with --domain the 2021 one);
    OUT.json adds boxes, timings and the images that failed. The camera is scaled to
    each image's size.

    An image that is missing, not an image, damaged, truncated or not of the camera's
    aspect ratio is listed on stderr and in OUT.json's `failed` list, and the others
    are predicted. Exit code: 0 every image predicted, 1 some failed, 2 none usable or
    bad arguments (and with --strict, the first unusable image)."""
    from satpose.geometry import Camera
    from satpose.inference.predict import predict_files

    # an export folder runs on onnxruntime + numpy + OpenCV, without importing torch
    cam = Camera.from_name(camera) if camera is not None else None
    res = predict_files(
        run,
        images,
        out,
        camera=cam,
        hist_match=hist_match,
        device=device,
        batch_size=batch_size,
        strict=strict,
        tta=tta,
        progress=progress,
        domain=None if domain is None else str(domain),
    )
    for f in res.failed:
        typer.echo(f"failed: {f}", err=True)
    csv_file, json_file = res.written
    n, k = len(res.predictions), len(res.failed)
    failed = f"; {k} failed (listed in {json_file.name})" if k else ""
    typer.echo(f"{n} images: wrote {csv_file} and {json_file}{failed}")
    if k:
        raise typer.Exit(1)
