"""`satpose render`: write a synthetic SPEED / SPEED+ style dataset."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from satpose.errors import SatposeError


def _pair(text: str, sep: str, what: str, example: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.lower().split(sep))
    except ValueError as e:
        raise SatposeError(f"{what} {text!r}: expected two integers like {example}") from e
    return a, b


def command(
    out: Annotated[Path, typer.Argument(help="Folder to write the dataset into.")],
    train: Annotated[int, typer.Option("--train", help="Training images.")] = 0,
    test: Annotated[
        int,
        typer.Option("--test", help="Test images (SPEED: test.json; SPEED+: lightbox/test.json)."),
    ] = 0,
    val: Annotated[
        int | None,
        typer.Option("--val", help="SPEED+ validation images (default: train // 10, at least 1)."),
    ] = None,
    layout: Annotated[str, typer.Option("--layout", help="speed or speedplus.")] = "speed",
    size: Annotated[
        str, typer.Option("--size", help="WIDTHxHEIGHT; intrinsics scale with it.")
    ] = "1920x1200",
    seed: Annotated[int, typer.Option("--seed", help="Same seed, same bytes.")] = 0,
    workers: Annotated[int, typer.Option("--workers", help="Processes (0: one per CPU core).")] = 1,
    shard: Annotated[
        str | None,
        typer.Option(
            "--shard",
            help="K/N: render only the K-th (1-based) of N disjoint parts, e.g. "
            "--shard $((SLURM_ARRAY_TASK_ID+1))/N; the label files appear when all parts "
            "are done (or run --merge).",
        ),
    ] = None,
    poses: Annotated[
        Path | None,
        typer.Option(
            "--poses", help="A SPEED label file: render exactly its poses as the train split."
        ),
    ] = None,
    appearance: Annotated[
        str,
        typer.Option(
            "--appearance",
            help="How the synthetic images look: speed (the fixed SPEED-like look), random "
            "(Earth families, materials, light and camera drawn per image: training data), "
            "heldout (the held-out Earth family and materials: measuring generalisation), "
            "or a YAML file (docs/rendering.md).",
        ),
    ] = "speed",
    backgrounds: Annotated[
        int,
        typer.Option(
            "--backgrounds",
            help="Also render N backgrounds without the spacecraft (the appearance's Earth "
            "or stars) into OUT/backgrounds/, for background-swap augmentation.",
        ),
    ] = 0,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Write into a non-empty folder anyway.")
    ] = False,
    merge: Annotated[
        bool,
        typer.Option("--merge", help="Only write the label files from finished shards."),
    ] = False,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
) -> None:
    """Render a synthetic dataset of the Tango-like spacecraft.

    SPEED layout: train.json + test.json; SPEED+ layout: synthetic/train.json,
    synthetic/validation.json and lightbox/test.json (a shifted domain). Every
    label also holds the mask's box, a mask, the projected keypoints and their
    visibility, the appearance and the Earth's family. An interrupted run resumes
    when rerun with the same options.
    """
    from satpose.render import render_dataset

    w, h = _pair(size, "x", "--size", "1920x1200")
    if workers < 0:
        raise SatposeError(f"--workers {workers}: must be 0 (all cores) or more")
    n_workers = workers or (os.cpu_count() or 1)
    from satpose.render.appearance import load_appearance

    look = load_appearance(appearance)  # a bad configuration fails before anything is written
    if train + test == 0 and poses is None:
        if backgrounds > 0:
            _backgrounds(out, backgrounds, layout, (w, h), seed, look, overwrite, progress)
            return
        raise SatposeError(
            "nothing to render: give --train N and/or --test M (or --poses, --backgrounds)"
        )
    root = render_dataset(
        out,
        n_train=train,
        n_test=test,
        n_val=val,
        layout=layout,  # type: ignore[arg-type]
        size=(w, h),
        seed=seed,
        workers=n_workers,
        shard=_pair(shard, "/", "--shard", "1/4") if shard else None,
        poses=poses,
        overwrite=overwrite,
        progress=progress,
        merge_only=merge,
        appearance=look,
    )
    from satpose.data.layout import split_paths

    first = "train" if layout == "speed" else "synthetic/train"
    if shard and not split_paths(root, layout, first).label_file.is_file():  # type: ignore[arg-type]
        typer.echo(f"wrote shard {shard} of {root}; the label files appear with the last shard")
    else:
        typer.echo(f"wrote {root}")
    if backgrounds > 0 and not merge:
        _backgrounds(out, backgrounds, layout, (w, h), seed, look, overwrite, progress)


def _backgrounds(out, n, layout, size, seed, look, overwrite, progress) -> None:  # noqa: ANN001
    """``--backgrounds N``: the appearance's Earth and sky without the spacecraft."""
    from satpose.render.backgrounds import render_backgrounds

    folder = render_backgrounds(
        out,
        n,
        layout=layout,
        size=size,
        seed=seed,
        appearance=look,
        overwrite=overwrite,
        progress=progress,
    )
    typer.echo(f"wrote {n} backgrounds to {folder}")
