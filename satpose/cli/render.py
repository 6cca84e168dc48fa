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
    visibility. An interrupted run resumes when rerun with the same options.
    """
    from satpose.render import render_dataset

    w, h = _pair(size, "x", "--size", "1920x1200")
    if workers < 0:
        raise SatposeError(f"--workers {workers}: must be 0 (all cores) or more")
    n_workers = workers or (os.cpu_count() or 1)
    if train + test == 0 and poses is None:
        raise SatposeError("nothing to render: give --train N and/or --test M (or --poses)")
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
    )
    from satpose.data.layout import split_paths

    first = "train" if layout == "speed" else "synthetic/train"
    if shard and not split_paths(root, layout, first).label_file.is_file():  # type: ignore[arg-type]
        typer.echo(f"wrote shard {shard} of {root}; the label files appear with the last shard")
    else:
        typer.echo(f"wrote {root}")
