"""`satpose validate`: check a SPEED / SPEED+ dataset and report every problem."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path

import typer

from satpose.errors import SatposeError


class DecodeMode(StrEnum):
    all = "all"
    sample = "sample"
    none = "none"


class LayoutName(StrEnum):
    speed = "speed"
    speedplus = "speedplus"


def command(
    path: Path | None = typer.Argument(
        None,
        help="Dataset root (SPEED: train.json + images/; SPEED+: camera.json + DOMAIN/).",
        show_default=False,
        metavar="PATH",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON document instead of text."),
    decode: DecodeMode = typer.Option(
        DecodeMode.all,
        "--decode",
        help="Decode all images, a random sample, or none. Every image's existence and "
        "header (size, channels, end marker) are checked in all modes.",
    ),
    sample: int = typer.Option(200, "--sample", min=1, help="Images decoded with --decode sample."),
    seed: int = typer.Option(0, "--seed", help="Seed of the --decode sample draw."),
    split: list[str] = typer.Option(
        None,
        "--split",
        metavar="NAME",
        help="Check only this split (repeatable; SPEED+ aliases: train, validation, lightbox...).",
    ),
    example: Path | None = typer.Option(
        None,
        "--example",
        metavar="DIR",
        help="Write a small example dataset to this folder first, then validate it.",
        show_default=False,
    ),
    layout: LayoutName = typer.Option(
        LayoutName.speed, "--layout", help="Layout of the --example dataset."
    ),
) -> None:
    """Check a SPEED or SPEED+ dataset: label files and fields, poses, images, satpose's extras.

    Prints each problem as 'file: reason', then a summary line. Exit code 0 when
    clean, 1 when problems were found, 2 when PATH is not a usable dataset.
    """
    from satpose.data.validate import validate_dataset

    try:
        if example is not None:
            if path is not None and Path(path) != Path(example):
                raise SatposeError("give either PATH or --example DIR, not both")
            from satpose.data.example import write_example_dataset

            path = write_example_dataset(example, layout=layout.value)
            if not as_json:
                typer.echo(f"wrote a small {layout.value} example dataset to {path}")
        if path is None:
            raise SatposeError("missing PATH (a dataset folder), or use --example DIR")
        report = validate_dataset(
            path,
            decode=decode.value,
            sample=sample,
            seed=seed,
            splits=split or None,
            progress=not as_json,
        )
    except SatposeError as e:
        typer.secho(f"error: {e}", err=True, fg="red")
        raise typer.Exit(2) from None
    except OSError as e:  # e.g. --example DIR not writable
        typer.secho(f"error: {e.filename or path}: {e.strerror or e}", err=True, fg="red")
        raise typer.Exit(2) from None
    if as_json:
        typer.echo(json.dumps(report.to_dict(), indent=2))
    else:
        for p in report.problems:
            typer.echo(str(p))
        typer.secho(report.summary(), fg="green" if report.ok else "red", bold=True)
    raise typer.Exit(0 if report.ok else 1)
