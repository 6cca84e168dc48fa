"""``satpose predict``: poses and boxes of images, as a Kelvins 2019 CSV and a JSON."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def command(
    run: Annotated[
        Path,
        typer.Argument(
            help="Run folder from `satpose train`, or an export folder from `satpose export` "
            "(then runs on ONNX Runtime, without torch)."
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
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    batch_size: Annotated[int, typer.Option(min=1)] = 16,
) -> None:
    """Predict q (q_vbs2tango) and r (metres) for each image. OUT.csv has the Kelvins
    2019 layout (filename, q1..q4, r1..r3, no header); OUT.json adds boxes and
    timings. The camera is scaled to each image's size."""
    from satpose.inference.onnx_predict import is_export

    if is_export(run):  # an ONNX export: onnxruntime + numpy + OpenCV, no torch import
        from satpose.geometry import Camera
        from satpose.inference.onnx_predict import predict_files

        cam = Camera.from_name(camera) if camera is not None else None
        n, written = predict_files(
            run, images, out, camera=cam, hist_match=hist_match, batch_size=batch_size
        )
        typer.echo(f"{n} images: wrote {written[0]} and {written[1]}")
        return

    from tqdm.auto import tqdm

    from satpose.data.images import list_images, read_gray
    from satpose.evaluation.evaluate import train_matcher
    from satpose.geometry import Camera
    from satpose.inference.predict import Predictor, write_predictions

    cam = Camera.from_name(camera) if camera is not None else None
    matcher = train_matcher(run) if hist_match else None
    pred = Predictor.from_run(run, device=device, camera=cam, matcher=matcher)
    paths = list_images(images)
    results = []
    for s in tqdm(range(0, len(paths), batch_size), desc="predict", unit="batch"):
        chunk = paths[s : s + batch_size]
        for p, r in zip(chunk, pred.predict([read_gray(p) for p in chunk]), strict=True):
            r.filename = p.name
            results.append(r)
    written = write_predictions(out, results, pred.camera)
    typer.echo(f"{len(results)} images: wrote {written[0]} and {written[1]}")
