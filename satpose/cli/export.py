"""`satpose export RUN --onnx OUT`: the detector and the pose network as ONNX, for
torch-free inference with onnxruntime (`satpose predict OUT IMAGES...`)."""

from __future__ import annotations

from pathlib import Path

import typer


def command(
    run: Path = typer.Argument(
        ...,
        help="Trained run folder (from `satpose train`), or a shipped model's name (an "
        "export folder cannot be exported again).",
    ),
    onnx: Path = typer.Option(..., "--onnx", help="Output folder for the ONNX export."),
    opset: int = typer.Option(18, "--opset", help="ONNX opset version."),
    exporter: str = typer.Option(
        "dynamo",
        "--exporter",
        help="dynamo (torch.export-based, the default) or torchscript (deprecated by "
        "PyTorch, several times faster to export).",
    ),
    check: bool = typer.Option(
        True, "--check/--no-check", help="Compare ONNX Runtime with PyTorch on random inputs."
    ),
) -> None:
    """Export the detector and the pose network as ONNX for torch-free inference.

    Exporting the quick preset's networks takes about half a minute on 2 CPU cores.

    Writes OUT/detector.onnx, OUT/pose.onnx and OUT/satpose_export.json (camera, input
    sizes, crop and pose-decoding constants). Run it with `satpose predict OUT IMAGES...`
    on an install with only the `onnx` extra (no torch).
    """
    from satpose.errors import SatposeError
    from satpose.inference.export import export_run
    from satpose.inference.load import resolve_model

    source = resolve_model(run)
    if source.kind == "export":
        raise SatposeError(
            f"{source.folder}: already an ONNX export; export the run folder it was made "
            "from (or predict / evaluate with this folder as it is)"
        )
    res = export_run(source.folder, onnx, opset=opset, exporter=exporter, check=check)
    for p in res.files:
        typer.echo(f"wrote {p}")
    if res.max_abs_diff is not None:
        typer.echo(f"ONNX Runtime vs PyTorch, max abs difference: {res.max_abs_diff:.2e}")
