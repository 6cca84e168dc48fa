"""Options that several subcommands take, written once."""

from __future__ import annotations

from typing import Annotated

import typer

Device = Annotated[str, typer.Option(help="cpu or cuda.")]
BatchSize = Annotated[int, typer.Option(min=1, help="Images per batch.")]
Progress = Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress bar.")]

#: ``--strict``: the first unusable image ends the command (each says so in its help).
Strict = Annotated[bool, typer.Option("--strict", help="Stop at the first unusable image.")]

#: ``--tta/--no-tta``: test-time augmentation on or off (default: the model's settings).
Tta = Annotated[
    bool | None,
    typer.Option(
        "--tta/--no-tta",
        help="Test-time augmentation (mirrored detector inputs, quarter-turned crops): "
        "more accurate, about 2.3 times the time (default: as the model's config says).",
        show_default=False,
    ),
]
