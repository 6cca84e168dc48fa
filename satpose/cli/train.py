"""``satpose train``: train the detector and the dual-channel pose network."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def command(
    data: Annotated[
        Path, typer.Argument(help="Dataset folder (SPEED or SPEED+ layout).", show_default=False)
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Run folder to write.")],
    preset: Annotated[
        str, typer.Option(help="Preset: 'quick' (CPU, ~15 min) or 'paper' (GPU, full size).")
    ] = "quick",
    config: Annotated[
        Path | None,
        typer.Option("--config", "-c", help="YAML file deep-merged over the preset."),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="Override one value, e.g. --set optim.lr=1e-3 (repeatable)."),
    ] = None,
    minutes: Annotated[
        float | None, typer.Option(help="Wall-time cap in minutes (stops with a checkpoint).")
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume/--no-resume", help="Continue an interrupted run in OUT.")
    ] = True,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Train again over a finished run in OUT.")
    ] = False,
    device: Annotated[
        str | None, typer.Option(help="auto, cpu or cuda (default: the config's).")
    ] = None,
    weights: Annotated[
        str | None,
        typer.Option(
            help="Start from these networks instead of random weights: a run folder or a "
            "shipped model's name (`satpose models`), e.g. tango-quick.",
        ),
    ] = None,
    progress: Annotated[bool, typer.Option("--progress/--no-progress")] = True,
    skip_bad_images: Annotated[
        bool,
        typer.Option(
            "--skip-bad-images",
            help="Leave out images that cannot be used (missing, damaged, truncated, "
            "of another aspect ratio) instead of stopping; dataset.json lists them.",
        ),
    ] = False,
) -> None:
    """Train on DATA into the run folder OUT (config.yaml, dataset.json, weights as
    safetensors, checkpoints/last.ckpt, history.csv, tb/). Multi-GPU: launch with
    ``torchrun --nproc-per-node N -m satpose train ...``."""
    from satpose.config import parse_set, resolve_config
    from satpose.training.api import train
    from satpose.training.runtime import configure_process

    overrides = parse_set(set_ or [])
    if device is not None:
        overrides["runtime.device"] = device
    kept = {}
    if weights is not None:
        from satpose.zoo import weights_sizes

        kept = weights_sizes(weights)  # also a clear error now for a bad name
        overrides["weights"] = weights
    cfg = resolve_config(preset, config, overrides, defaults=kept)
    if kept:
        p, d = cfg.model.pose, cfg.model.detector
        typer.echo(
            f"fine-tuning {weights}: pose input {p.input_size[0]}x{p.input_size[1]}, "
            f"refinement window {d.refine_scale}x the box (--set to change)"
        )
    configure_process(cfg)
    res = train(
        data,
        out,
        cfg,
        minutes=minutes,
        resume=resume,
        overwrite=overwrite,
        progress=progress,
        skip_bad_images=skip_bad_images,
    )
    state = "finished" if res.finished else f"stopped ({res.stopped_by}); rerun to resume"
    typer.echo(
        f"{out}: {state} after {res.steps} steps; best validation SPEED score "
        f"{res.best_score:.5f} ({res.best_label}); "
        f"{res.nonfinite_skipped} non-finite batches skipped"
    )
