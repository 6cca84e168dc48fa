"""The bad inputs of ``bench_faults.py``: labels, images, configs, run folders, ONNX
folders and storage URLs of each kind it tries, each run through the ``satpose``
command, with the exit code and the first line of what it printed on stderr."""

# ruff: noqa: E501  (the cases read as a table, one a line)

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
HOLD = (
    "import sys, time\n"
    "from satpose.locks import folder_lock\n"
    "with folder_lock(sys.argv[1], 'training into', part='train'):\n"
    "    print('held', flush=True)\n"
    "    time.sleep(600)\n"
)


def _message(proc: subprocess.CompletedProcess, base: Path) -> str:
    """The first error or failure line (with how many more lines it had), paths shown
    relative to the bench folder."""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    first = next((ln for ln in lines if ln.startswith(("error:", "failed:"))), None)
    if first is None:
        out = [ln for ln in proc.stdout.splitlines() if ln.strip()]
        first = out[-1] if out else (lines[-1] if lines else "")
        rest = 0
    else:
        rest = len(lines) - lines.index(first) - 1
    text = first.replace(str(base) + "/", "").replace(str(base), ".")
    return text[:220] + (f" (+{rest} lines)" if rest else "")


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _damage_images(data: Path) -> Path:
    """One truncated JPEG and one garbage file among the training images."""
    images = sorted((data / "synthetic" / "images").glob("*.jpg"))
    whole = images[1].read_bytes()
    images[1].write_bytes(whole[: len(whole) // 2])
    images[2].write_bytes(b"<html>404</html>")
    return data / "synthetic" / "images"


def _cases(base: Path, data: Path, run: Path | None, cfg: Path) -> list[tuple[str, str, list]]:
    """(kind, what, satpose arguments); folders are prepared here."""
    sat = [sys.executable, "-m", "satpose"]
    bad_json = _copy(data, base / "in-json")
    (bad_json / "synthetic" / "train.json").write_text('[{"filename": "img000000.jpg", ')
    no_name = _copy(data, base / "in-noname")
    (no_name / "synthetic" / "train.json").write_text('[{"q_vbs2tango_true": [1, 0, 0, 0]}]')
    bad_images = _copy(data, base / "in-images")
    folder = _damage_images(bad_images)
    (base / "empty").mkdir()
    (base / "bad.yaml").write_text("optim:\n  lrr: 0.1\n")
    (base / "tune-bad.yaml").write_text("space: {}\n")
    (base / "not-a-run").mkdir()
    (base / "not-a-run" / "notes.txt").write_text("x")
    out = ["--no-progress"]
    cases = [
        ("labels", "label file cut off (not JSON): validate", [*sat, "validate", bad_json]),
        (
            "labels",
            "label file cut off (not JSON): train",
            [*sat, "train", bad_json, "--out", base / "r1", "-c", cfg, *out],
        ),  # fmt: skip
        ("labels", "a row without a filename: validate", [*sat, "validate", no_name]),
        (
            "images",
            "truncated JPEG + garbage JPEG: train",
            [*sat, "train", bad_images, "--out", base / "r2", "-c", cfg, *out],
        ),  # fmt: skip
        (
            "images",
            "the same, --skip-bad-images",
            [
                *sat,
                "train",
                bad_images,
                "--out",
                base / "r3",
                "-c",
                cfg,
                "--set",
                "optim.epochs=1",
                "--skip-bad-images",
                *out,
            ],
        ),  # fmt: skip
        (
            "configs",
            "unknown key in a training config",
            [*sat, "train", data, "--out", base / "r4", "-c", base / "bad.yaml"],
        ),  # fmt: skip
        (
            "configs",
            "--set with a value of the wrong type",
            [*sat, "train", data, "--out", base / "r5", "--set", "optim.epochs=many"],
        ),  # fmt: skip
        (
            "configs",
            "tune config with an empty search space",
            [*sat, "tune", base / "tune-bad.yaml", "--study", "s", "--out", base / "t0"],
        ),  # fmt: skip
        (
            "configs",
            "storage URL with a password, unreachable",
            [
                *sat,
                "tune",
                base / "tune-bad.yaml",
                "--study",
                "s",
                "--storage",
                "postgresql://tuner:hunter2@127.0.0.1:1/db",
            ],
        ),  # fmt: skip
        (
            "run folders",
            "predict from a folder that is not a run",
            [
                *sat,
                "predict",
                base / "not-a-run",
                data / "lightbox" / "images",
                "--out",
                base / "p1",
            ],
        ),  # fmt: skip
        (
            "run folders",
            "train into a folder that is not a run",
            [*sat, "train", data, "--out", base / "not-a-run", "-c", cfg, *out],
        ),  # fmt: skip
    ]
    if run is not None:
        cases += _run_cases(base, data, run, folder, cfg)
    return cases


def _run_cases(base: Path, data: Path, run: Path, folder: Path, cfg: Path) -> list:
    sat = [sys.executable, "-m", "satpose"]
    no_pose = _copy(run, base / "run-nopose")
    (no_pose / "pose.safetensors").unlink()
    cut = _copy(run, base / "run-cut")
    w = (cut / "pose.safetensors").read_bytes()
    (cut / "pose.safetensors").write_bytes(w[: len(w) // 3])
    test = ["--out", base / "p"]
    cases = [
        (
            "images",
            "truncated + garbage JPEG among good ones: predict",
            [*sat, "predict", run, folder, *test],
        ),  # fmt: skip
        ("images", "the same, --strict", [*sat, "predict", run, folder, "--strict", *test]),
        (
            "images",
            "folder holding no images: predict",
            [*sat, "predict", run, base / "empty", *test],
        ),  # fmt: skip
        (
            "images",
            "truncated + garbage JPEG in the split: evaluate",
            [*sat, "evaluate", run, base / "in-images", "--split", "train", "--out", base / "e1"],
        ),  # fmt: skip
        (
            "run folders",
            "run without pose.safetensors: predict",
            [*sat, "predict", no_pose, data / "lightbox" / "images", *test],
        ),  # fmt: skip
        (
            "run folders",
            "run with a truncated pose.safetensors: evaluate",
            [*sat, "evaluate", cut, data, "--out", base / "e2"],
        ),  # fmt: skip
        (
            "run folders",
            "finished run, train again without --overwrite",
            [*sat, "train", data, "--out", run, "-c", cfg, "--no-progress"],
        ),  # fmt: skip
        (
            "run folders",
            "run folder held by another training process",
            [*sat, "train", data, "--out", base / "held", "-c", cfg, "--no-progress"],
        ),  # fmt: skip
    ]
    export = base / "export"
    done = subprocess.run([*sat, "export", run, "--out", export], cwd=REPO, env=ENV, capture_output=True)  # fmt: skip
    if done.returncode == 0:
        cases += _onnx_cases(base, data, export)
    return cases


def _onnx_cases(base: Path, data: Path, export: Path) -> list:
    sat = [sys.executable, "-m", "satpose"]
    images = data / "lightbox" / "images"
    cut = _copy(export, base / "export-cut")
    onnx = sorted(cut.glob("*.onnx"))[0]
    onnx.write_bytes(onnx.read_bytes()[:1000])
    missing = _copy(export, base / "export-missing")
    sorted(missing.glob("*.onnx"))[-1].unlink()
    bad_info = _copy(export, base / "export-info")
    (bad_info / "satpose_export.json").write_text("{")
    return [
        (
            "ONNX folders",
            f"{onnx.name} cut to 1000 bytes: predict",
            [*sat, "predict", cut, images, "--out", base / "o1"],
        ),  # fmt: skip
        (
            "ONNX folders",
            "an .onnx file missing: predict",
            [*sat, "predict", missing, images, "--out", base / "o2"],
        ),  # fmt: skip
        (
            "ONNX folders",
            "satpose_export.json not JSON: predict",
            [*sat, "predict", bad_info, images, "--out", base / "o3"],
        ),  # fmt: skip
    ]


def _held(base: Path) -> Callable[[], None]:
    """A process holding ``base/held``'s training lock; returns how to stop it."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(base / "held")], cwd=REPO, env=ENV, stdout=subprocess.PIPE
    )
    assert proc.stdout is not None
    proc.stdout.readline()
    return lambda: (os.kill(proc.pid, signal.SIGKILL), proc.wait())


def bad_input_rows(
    base: Path, data: Path, run: Path | None, cfg: Path
) -> list[tuple[str, str, int, str]]:
    """Every case's (kind, input, exit code, message)."""
    rows = []
    stop = _held(base)
    try:
        for kind, what, cmd in _cases(base, data, run, cfg):
            proc = subprocess.run(
                list(map(str, cmd)), cwd=REPO, env=ENV, capture_output=True, text=True, timeout=600
            )
            rows.append((kind, what, proc.returncode, _message(proc, base)))
    finally:
        stop()
    return rows
