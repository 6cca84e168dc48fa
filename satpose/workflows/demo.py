"""``satpose demo [OUT]``: the whole job on built-in synthetic data, from an empty
folder: render a small SPEED-layout dataset, train the ``quick`` preset, evaluate on
the test split, write the report, print Table II and the report's path.

Sized to finish within 20 minutes on 2 CPU cores (rendering, then training fitted
to the minutes left, then evaluation and report). Each finished step is recorded in
``OUT/demo.json``; a rerun skips finished steps and resumes an interrupted one
(rendering and training both resume from where they stopped).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from satpose.errors import SatposeError
from satpose.fileio import atomic_write_bytes, atomic_write_text, read_json

STATE_FILE = "demo.json"
TOTAL_MINUTES = 20.0
RESERVE_MINUTES = 1.5  # evaluation + report after training (about 15 s), and a margin


@dataclass(frozen=True)
class DemoSize:
    """How big the demo is: images, their size, and config overrides of ``quick``."""

    name: str
    n_train: int
    n_test: int
    size: tuple[int, int]  # (width, height)
    max_train_minutes: float
    overrides: dict = field(default_factory=dict)


#: Overrides of ``quick`` for a fine-tune from a shipped model: the detector alone, at a
#: twentieth of the preset's learning rate; the pose network is kept as shipped. (At the
#: preset's rates an early tango-quick's pose went from 6.7 to 12.8 deg median validation
#: rotation error in its second epoch and lost 0.03 IoU. The shipped pose network learnt
#: from 72,000 crops and more; 15 minutes on the demo's 2,000 renders, on every step at a
#: tenth of the preset's rate, only moved its test errors by the noise of the
#: validation that picks the epoch: two runs gave 1.73 and 1.87 deg, 5 and 9 % over
#: 90 deg, against 1.72 deg and 6 % for the shipped model on the same 100 images; their
#: detectors ran two refinement passes, the shipped model's one.)
FINE_TUNE = {"optim.pose_every": 0, "optim.detector_lr": 2e-4}

#: At 960x600, the size the shipped networks were trained at (at 640x400 the spacecraft
#: spans fewer pixels: tango-quick's flips went from 4.4 % to 7.1 % on 1,000 images).
FULL = DemoSize("full", n_train=2000, n_test=100, size=(960, 600), max_train_minutes=15.0)
#: Seconds, for the tests: tiny networks, a few steps.
TINY = DemoSize(
    "tiny",
    n_train=10,
    n_test=4,
    size=(160, 100),
    max_train_minutes=1.0,
    overrides={
        "model.pose.input_size": [64, 64],
        "model.pose.d_model": 16,
        "model.pose.dim_feedforward": 32,
        "model.pose.head_hidden": 32,
        "model.detector.input_size": [48, 80],
        "model.detector.channels": 8,
        "data.batch_size": 4,
        "data.workers": 0,
        "data.max_val_images": 2,
        "optim.epochs": 1,
        "runtime.max_steps": 2,
        "runtime.fit_to_minutes": False,
        "runtime.checkpoint_every": 1,
    },
)


@dataclass
class DemoResult:
    metrics: dict
    report: Path
    seconds: float


def _read_state(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        return read_json(path)
    except SatposeError:
        return {}  # a partial write cannot happen (atomic), but a hand-edited file can


def _write_state(path: Path, state: dict) -> None:
    atomic_write_text(path, json.dumps(state, indent=2) + "\n")


def _run_finished(run: Path) -> bool:
    from satpose.training.checkpoint import load_state
    from satpose.training.run_folder import CKPT_NAME

    last = run / CKPT_NAME
    return last.is_file() and bool(load_state(last).get("finished"))


def _render(data: Path, size: DemoSize, workers: int, progress: bool) -> None:
    from satpose.render import render_dataset

    render_dataset(data, n_train=size.n_train, n_test=size.n_test, size=size.size, seed=0,
                   workers=workers, progress=progress)  # fmt: skip


def _render_in_child(data: Path, size: DemoSize, workers: int, progress: bool) -> None:
    """Render in a fresh (spawned) process: an OpenGL (EGL) context and torch in one
    process can crash it, so the training that follows never shares one with it."""
    import multiprocessing

    proc = multiprocessing.get_context("spawn").Process(
        target=_render, args=(data, size, workers, progress)
    )
    proc.start()
    proc.join()
    if proc.exitcode != 0:
        raise SatposeError(f"{data}: rendering failed (exit code {proc.exitcode}); rerun to resume")


def _write_contact_sheet(data: Path, path: Path) -> None:
    """The first 12 training images, tiled, as a PNG (written atomically)."""

    import cv2

    from satpose.report.contact_sheet import contact_sheet

    ok, png = cv2.imencode(".png", contact_sheet(data, "train", n=12, cols=4, width=320))
    if not ok:
        return
    atomic_write_bytes(path, png.tobytes())


def _open_state(out: Path, size: DemoSize) -> tuple[Path, dict]:
    """The demo folder's state file and its contents (empty for a new folder);
    SatposeError when ``out`` is a file or holds a demo of another size."""
    if out.exists() and not out.is_dir():
        raise SatposeError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / STATE_FILE
    state = _read_state(state_path)
    held = state.get("size", {})  # {} in a new folder
    if state and (held.get("name"), held.get("size")) != (size.name, list(size.size)):
        wh = "x".join(str(v) for v in held.get("size") or ()) or "unknown size"
        raise SatposeError(
            f"{state_path}: this folder holds a {held.get('name')!r} demo at {wh} (this "
            f"one is {size.name!r} at {size.size[0]}x{size.size[1]}); use another folder"
        )
    state.setdefault("size", asdict(size))
    return state_path, state


#: The shipped model the demo fine-tunes (``satpose models``), when installed.
SHIPPED = "tango-quick"


def start_weights(size: DemoSize, from_scratch: bool) -> str | None:
    """The shipped model to fine-tune from, or None for random weights (asked for,
    the tiny test size, or no shipped model in this installation)."""
    from satpose.zoo import shipped_models

    if from_scratch or size.overrides:
        return None
    return SHIPPED if SHIPPED in {m.name for m in shipped_models()} else None


def fine_tune_overrides(weights: str) -> dict:
    """Overrides of ``quick`` for the demo's fine-tune of ``weights``: :data:`FINE_TUNE`,
    the sizes the weights were trained at (:func:`satpose.zoo.weights_sizes`) and the
    weights."""
    from satpose.zoo import weights_sizes

    return {**FINE_TUNE, **weights_sizes(weights), "weights": weights}


def _train(
    data: Path,
    run: Path,
    size: DemoSize,
    minutes: float,
    echo: Callable,
    progress: bool,
    weights: str | None,
) -> None:
    """Train (or resume) the quick preset for at most ``minutes`` into ``run``, from
    ``weights`` (a shipped model's name) or random weights."""
    from satpose.config import apply_overrides, load_preset
    from satpose.training.api import train
    from satpose.training.runtime import configure_process

    if _run_finished(run):
        echo(f"[2/4] training already finished in {run}")
        return
    tune = fine_tune_overrides(weights) if weights else {"weights": None}
    cfg = apply_overrides(load_preset("quick"), {**size.overrides, **tune})
    start = f"fine-tuning {weights}'s detector" if weights else "training from random weights"
    echo(f"[2/4] {start}: the quick preset for at most {minutes:.1f} min into {run}")
    configure_process(cfg)
    res = train(data, run, cfg, minutes=minutes, resume=True, progress=progress)
    echo(f"      best validation SPEED score {res.best_score:.4f} "
         f"({res.best_label}, {res.steps} steps)")  # fmt: skip


def run_demo(
    out: str | Path,
    *,
    tiny: bool = False,
    from_scratch: bool = False,
    echo: Callable[[str], None] = print,
) -> DemoResult:
    """Run (or resume) the demo in ``out``; returns Table II metrics and the report path.

    Training fine-tunes the detector of the shipped ``tango-quick`` model when it is
    installed, its pose network kept as shipped (:data:`FINE_TUNE`; unless
    ``from_scratch``), else trains both from random weights."""
    from satpose.report.report import build_report, table2_text

    size = TINY if tiny else FULL
    out = Path(out)
    state_path, state = _open_state(out, size)
    done: dict = state.setdefault("done", {})
    data, run = out / "data", out / "run"
    t0 = time.monotonic()

    def mark(step: str) -> None:
        done[step] = round(time.monotonic() - t0, 1)
        _write_state(state_path, state)

    w, h = size.size
    if "render" not in done:
        echo(f"[1/4] rendering {size.n_train} training and {size.n_test} test images "
             f"({w}x{h}) into {data}")  # fmt: skip
        _render_in_child(data, size, workers=1 if tiny else 2, progress=not tiny)  # fmt: skip
        mark("render")
    else:
        echo(f"[1/4] dataset already rendered in {data}")

    sheet = out / "contact_sheet.png"
    if not sheet.is_file():
        _write_contact_sheet(data, sheet)

    if "train" not in done:
        left = TOTAL_MINUTES - RESERVE_MINUTES - (time.monotonic() - t0) / 60.0
        minutes = max(1.0, min(size.max_train_minutes, left))
        weights = start_weights(size, from_scratch)
        _train(data, run, size, minutes, echo, progress=not tiny, weights=weights)
        mark("train")
    else:
        echo(f"[2/4] already trained in {run}")

    metrics_path = run / "eval" / "test" / "metrics.json"
    if "evaluate" not in done or not metrics_path.is_file():
        echo("[3/4] evaluating on the test split")
        from satpose.evaluation.evaluate import evaluate_run

        evaluate_run(run, data, split="test", progress=not tiny)
        mark("evaluate")
    else:
        echo(f"[3/4] already evaluated: {metrics_path}")

    html = run / "report" / "report.html"
    if "report" not in done or not html.is_file():
        echo("[4/4] writing the report")
        html = build_report(run, split="test").html
        mark("report")
    else:
        echo(f"[4/4] report already written: {html}")
    metrics = read_json(metrics_path)
    seconds = time.monotonic() - t0
    echo("")
    echo(f"Table II on {metrics.get('n', size.n_test)} synthetic test images ({w}x{h}):")
    echo(table2_text(metrics))
    echo(f"report: {html}")
    echo(f"contact sheet of the training images: {sheet}")
    echo(f"done in {seconds / 60:.1f} min (this invocation)")
    return DemoResult(metrics, html, seconds)
