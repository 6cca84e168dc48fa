"""`satpose render`: write a synthetic SPEED / SPEED+ style dataset."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from satpose.errors import SatposeError

if TYPE_CHECKING:
    from satpose.render.appearance import Appearance
    from satpose.render.target import RenderTarget


def _pair(text: str, sep: str, what: str, example: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.lower().split(sep))
    except ValueError as e:
        raise SatposeError(f"{what} {text!r}: expected two integers like {example}") from e
    return a, b


# The options, one alias each (the command's signature stays readable).
_Out = Annotated[Path, typer.Argument(help="Folder to write the dataset into.")]
_Train = Annotated[int, typer.Option("--train", help="Training images.")]
_Test = Annotated[
    int,
    typer.Option("--test", help="Test images (SPEED: test.json; SPEED+: lightbox/test.json)."),
]
_Val = Annotated[
    int | None,
    typer.Option("--val", help="SPEED+ validation images (default: train // 10, at least 1)."),
]
_Layout = Annotated[str, typer.Option("--layout", help="speed or speedplus.")]
_Size = Annotated[str, typer.Option("--size", help="WIDTHxHEIGHT; intrinsics scale with it.")]
_Seed = Annotated[int, typer.Option("--seed", help="Same seed, same bytes.")]
_Workers = Annotated[int, typer.Option("--workers", help="Processes (0: one per CPU core).")]
_Shard = Annotated[
    str | None,
    typer.Option(
        "--shard",
        help="K/N: render only the K-th (1-based) of N disjoint parts, e.g. "
        "--shard $((SLURM_ARRAY_TASK_ID+1))/N; the label files appear when all parts "
        "are done (or run --merge).",
    ),
]
_Poses = Annotated[
    Path | None,
    typer.Option(
        "--poses", help="A SPEED label file: render exactly its poses as the train split."
    ),
]
_Appearance = Annotated[
    str,
    typer.Option(
        "--appearance",
        help="How the synthetic images look: speed (the fixed SPEED-like look), random "
        "(Earth families, materials, light and camera drawn per image: training data), "
        "heldout (the held-out Earth family and materials: measuring generalisation), "
        "or a YAML file (docs/rendering.md).",
    ),
]
_Backgrounds = Annotated[
    int,
    typer.Option(
        "--backgrounds",
        help="Also render N backgrounds without the spacecraft (the appearance's Earth "
        "or stars) into OUT/backgrounds/, for background-swap augmentation.",
    ),
]
_Overwrite = Annotated[
    bool, typer.Option("--overwrite", help="Write into a non-empty folder anyway.")
]
_Merge = Annotated[
    bool,
    typer.Option("--merge", help="Only write the label files from finished shards."),
]
_Progress = Annotated[bool, typer.Option(help="Show a progress bar.")]
_Crops = Annotated[
    int,
    typer.Option(
        "--crops",
        help="Render N pose-network training crops instead of a dataset: square "
        "windows about the jittered true box of SPEED-like poses in --size images, "
        "in shards of 1,000 (satpose train trains the pose network on the folder).",
    ),
]
_CutFrom = Annotated[
    Path | None,
    typer.Option(
        "--cut-from",
        help="Cut training crops from this SPEED-layout dataset's --split images "
        "instead (about each image's jittered true box).",
    ),
]
_Split = Annotated[str, typer.Option("--split", help="With --cut-from: its split.")]
_CropSize = Annotated[int, typer.Option("--crop-size", help="Crops: the side in pixels.")]
_Spacecraft = Annotated[
    str,
    typer.Option(
        "--spacecraft",
        help="The built-in spacecraft to render: tango (SPEED's) or relay (satpose "
        "models lists what a model is for); or a dataset or crop folder, to render more "
        "of the object its spacecraft.json records (e.g. crops for fine-tuning).",
    ),
]
_Mesh = Annotated[
    Path | None,
    typer.Option(
        "--mesh",
        help="Render this mesh file instead (OBJ, GLB / glTF, STL, PLY; metres, body "
        "frame as given); copied into OUT/spacecraft/.",
    ),
]
_Keypoints = Annotated[
    Path | None,
    typer.Option(
        "--keypoints",
        help="With --mesh: a JSON list of [x, y, z] body-frame keypoints (or "
        '{"keypoints": [...], "edges": [[i, j], ...]}); without it 12 are picked on '
        "the mesh's convex hull.",
    ),
]


def command(
    out: _Out,
    train: _Train = 0,
    test: _Test = 0,
    val: _Val = None,
    layout: _Layout = "speed",
    size: _Size = "1920x1200",
    seed: _Seed = 0,
    workers: _Workers = 1,
    shard: _Shard = None,
    poses: _Poses = None,
    appearance: _Appearance = "speed",
    backgrounds: _Backgrounds = 0,
    overwrite: _Overwrite = False,
    merge: _Merge = False,
    progress: _Progress = True,
    crops: _Crops = 0,
    cut_from: _CutFrom = None,
    split: _Split = "train",
    crop_size: _CropSize = 160,
    spacecraft: _Spacecraft = "tango",
    mesh: _Mesh = None,
    keypoints: _Keypoints = None,
) -> None:
    """Render a synthetic dataset of a spacecraft (the Tango-like one by default).

    SPEED layout: train.json + test.json; SPEED+ layout: synthetic/train.json,
    synthetic/validation.json and lightbox/test.json (a shifted domain). Every
    label also holds the mask's box, a mask, the projected keypoints and their
    visibility, the appearance and the Earth's family; spacecraft.json names the
    object. An interrupted run resumes when rerun with the same options.
    """
    w, h = _pair(size, "x", "--size", "1920x1200")
    if cut_from is not None:  # the object is the source dataset's
        if mesh is not None or keypoints is not None or spacecraft != "tango":
            raise SatposeError(
                f"{cut_from}: --cut-from takes the spacecraft from the dataset's "
                "spacecraft.json; drop --spacecraft / --mesh / --keypoints"
            )
        _crops(out, crops, cut_from, split, crop_size, (w, h), seed, appearance, None)
        return
    target = _target(spacecraft, mesh, keypoints)
    if crops:
        _crops(out, crops, cut_from, split, crop_size, (w, h), seed, appearance, target)
        return
    from satpose.render import render_dataset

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
        target=target,
    )
    from satpose.data.layout import split_paths

    first = "train" if layout == "speed" else "synthetic/train"
    if shard and not split_paths(root, layout, first).label_file.is_file():  # type: ignore[arg-type]
        typer.echo(f"wrote shard {shard} of {root}; the label files appear with the last shard")
    else:
        typer.echo(f"wrote {root}")
    if backgrounds > 0 and not merge:
        _backgrounds(out, backgrounds, layout, (w, h), seed, look, overwrite, progress)


def _target(spacecraft: str, mesh: Path | None, keypoints: Path | None) -> RenderTarget:
    """The object ``--spacecraft`` / ``--mesh`` / ``--keypoints`` name (read before
    anything is written); says so when the keypoints were picked on the mesh."""
    from satpose.render.target import load_target

    if mesh is not None and spacecraft != "tango":
        raise SatposeError(f"{mesh}: give --mesh FILE or --spacecraft NAME, not both")
    target = load_target(spacecraft, mesh, keypoints)
    sc = target.spacecraft
    if mesh is not None and "keypoints_from" in sc.extra:
        typer.echo(
            f"{mesh}: no --keypoints; picked {sc.n_keypoints} on the mesh "
            f"({sc.extra['keypoints_from']}), written to spacecraft.json"
        )
    return target


def _backgrounds(
    out: Path,
    n: int,
    layout: str,
    size: tuple[int, int],
    seed: int,
    look: Appearance,
    overwrite: bool,
    progress: bool,
) -> None:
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


def _crops(
    out: Path,
    n: int,
    cut_from: Path | None,
    split: str,
    side: int,
    size: tuple[int, int],
    seed: int,
    appearance: str,
    target: RenderTarget | None,
) -> None:
    """``--crops`` / ``--cut-from``: a crop dataset (satpose.data.crops), rendered with
    the appearance; an interrupted run resumes (finished shards are kept)."""
    import time

    if side < 16:
        raise SatposeError(f"--crop-size {side}: at least 16 pixels")
    if n < 0:
        raise SatposeError(f"--crops {n}: must be positive")
    t0 = time.monotonic()

    def shown(path: Path) -> None:
        typer.echo(f"{path} ({time.monotonic() - t0:.0f} s)")

    if cut_from is not None:
        from satpose.data.crops import cut_shards

        cut_shards(cut_from, out, seed=seed, split=split, crop=side, on_shard=shown)
    else:
        from satpose.render.appearance import load_appearance
        from satpose.render.crops import render_shards

        look = load_appearance(appearance)  # a bad configuration fails before rendering
        render_shards(
            out,
            seed=seed,
            n=n,
            crop=side,
            size=size,
            appearance=look,
            on_shard=shown,
            target=target,
        )
    typer.echo(f"wrote {out}")
