"""``satpose evaluate``: the paper's Table II and the SPEED / SPEED+ scores of a run."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from satpose.cli.options import BatchSize, Device, Progress, Strict, Tta


def command(
    run: Annotated[
        Path,
        typer.Argument(
            help="Run folder from `satpose train`, a shipped model's name (`satpose "
            "models`), or an export folder from `satpose export` (then runs on ONNX "
            "Runtime; the same Table II up to float rounding)."
        ),
    ],
    data: Annotated[Path, typer.Argument(help="Dataset folder with a labelled split.")],
    split: Annotated[
        str | None,
        typer.Option(help="Split to score (default: test, else the validation split)."),
    ] = None,
    domain: Annotated[
        str | None, typer.Option(help="SPEED+ domain, e.g. lightbox or sunlamp (its test split).")
    ] = None,
    hist_match: Annotated[
        bool,
        typer.Option(
            "--hist-match/--no-hist-match",
            help="Match each image's histogram to the training images first.",
        ),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Output folder (default RUN/eval/SPLIT/; for a shipped model "
            "NAME-eval/SPLIT/ in the working directory)."
        ),
    ] = None,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite", help="Replace the result already in the output folder, if any."
        ),
    ] = False,
    first: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Score only the split's first N images (a quick look: its scores are "
            "of those N alone, not of the split).",
        ),
    ] = None,
    device: Device = "cpu",
    batch_size: BatchSize = 16,
    strict: Strict = False,
    tta: Tta = None,
    progress: Progress = True,
) -> None:
    """Run detector + crop + pose on a split of DATA, print Table II with the SPEED 2019
    and SPEED+ scores (and IoU and errors by background and by object size), and
    write per_image.csv and metrics.json.

    Every image is checked first. An unusable one (missing, not an image, damaged,
    truncated, another aspect ratio) is listed on stderr and in metrics.json's
    `failed` list and counted as a failure: it has no estimate, so the scores over all
    images are undefined (`-`); `readable` in metrics.json and the last line give them
    over the other images.

    An earlier result in the output folder is never replaced silently: the command
    stops before scoring, naming the folder; give --out DIR to keep both, or
    --overwrite to replace it.

    Exit code: 0 every image scored, 1 some failed, 2 none usable, an earlier result
    in the way or bad arguments (and with --strict, any unusable image)."""
    from satpose.evaluation.evaluate import evaluate_run

    res = evaluate_run(
        run, data, split=split, domain=domain, hist_match=hist_match, out=out, device=device,
        batch_size=batch_size, strict=strict, tta=tta, overwrite=overwrite, first=first,
        progress=progress,
    )  # fmt: skip
    _print_result(res)
    if res.failed:
        raise typer.Exit(1)


def _print_result(res) -> None:
    """The failures (stderr), Table II, the groups, the readable images' scores and the
    files written."""
    from satpose.metrics import PAPER_TABLE2, format_groups, format_table2
    from satpose.metrics.table2 import SCORE_DECIMALS, format_number

    for name, why in res.failed.items():
        typer.echo(f"failed: {name}: {why}", err=True)
    typer.echo(format_table2(res.summary, compare=PAPER_TABLE2))
    groups = format_groups(res.summary)
    if groups:
        typer.echo(f"\nBy background and by object size:\n{groups}")
    if res.failed:
        r = res.summary["readable"]
        typer.echo(
            f"{len(res.failed)} of {res.summary['n']} images failed and count as missing "
            f"poses; over the {r['n']} readable images: SPEED score "
            f"{format_number(r['speed_score'], SCORE_DECIMALS)}, SPEED+ score "
            f"{format_number(r['speedplus_score'], SCORE_DECIMALS)}"
        )
    typer.echo(f"wrote {res.out_dir / 'per_image.csv'} and {res.out_dir / 'metrics.json'}")
