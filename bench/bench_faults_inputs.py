"""The bad inputs of ``bench_faults.py``: labels, images, configs, run folders, ONNX
folders and storage URLs of each kind it tries, each run through the ``satpose``
command, with the exit code and the first line of what it printed on stderr."""

# ruff: noqa: E501 (the cases read as a table, one a line)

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
    """The first error or failure line (with how many more lines there were), else the
    first note on stderr and the output's first and last lines; paths shown relative
    to the bench folder."""
    err = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    out = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    first = next((ln for ln in err if ln.startswith(("error:", "failed:"))), None)
    if first is not None:
        rest = len(err) - err.index(first) - 1
        text = first + (f" (+{rest} lines)" if rest else "")
    else:
        text = " / ".join(dict.fromkeys([*err[:1], *out[:1], *out[-1:]]))
    return text.replace(str(base) + "/", "").replace(str(base), ".")[:300]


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


def _cases(base: Path, data: Path, run: Path, cfg: Path) -> list[tuple[str, str, list]]:
    """(kind, what, satpose arguments); the bad folders and files are made here."""
    b = base
    bad_json = _copy(data, b / "in-json")
    (bad_json / "synthetic" / "train.json").write_text('[{"filename": "img000000.jpg", ')
    no_name = _copy(data, b / "in-noname")
    (no_name / "synthetic" / "train.json").write_text('[{"q_vbs2tango_true": [1, 0, 0, 0]}]')
    bad_images = _copy(data, b / "in-images")
    folder = _damage_images(bad_images)
    (b / "empty").mkdir()
    (b / "bad.yaml").write_text("optim:\n  lrr: 0.1\n")
    (b / "tune-bad.yaml").write_text("space: {}\n")
    (b / "tune-ok.yaml").write_text(
        "space: {a: {low: 0.0, high: 1.0}}\n"
        "objective: {kind: python, target: satpose.tune.synthetic:quadratic}\n"
    )
    (b / "not-a-run").mkdir()
    (b / "not-a-run" / "notes.txt").write_text("x")
    tiny = ["-c", cfg, "--no-progress"]
    url = "postgresql://tuner:hunter2@127.0.0.1:1/db"
    # fmt: off
    return [
        ("labels", "label file cut off (not JSON): validate", ["validate", bad_json]),
        ("labels", "the same: train", ["train", bad_json, "--out", b / "r1", *tiny]),
        ("labels", "a row without a filename: validate", ["validate", no_name]),
        ("images", "truncated + garbage JPEG: train", ["train", bad_images, "--out", b / "r2", *tiny]),
        ("images", "the same, --skip-bad-images", ["train", bad_images, "--out", b / "r3", *tiny, "--set", "optim.epochs=1", "--skip-bad-images"]),
        ("images", "the same, among good ones: predict", ["predict", run, folder, "--out", b / "p"]),
        ("images", "the same, predict --strict", ["predict", run, folder, "--strict", "--out", b / "p"]),
        ("images", "the same, in the split: evaluate", ["evaluate", run, bad_images, "--split", "train", "--out", b / "e1"]),
        ("images", "folder holding no images: predict", ["predict", run, b / "empty", "--out", b / "p"]),
        ("configs", "unknown key in a training config", ["train", data, "--out", b / "r4", "-c", b / "bad.yaml"]),
        ("configs", "--set with a value of the wrong type", ["train", data, "--out", b / "r5", "--set", "optim.epochs=many"]),
        ("configs", "tune config with an empty search space", ["tune", b / "tune-bad.yaml", "--study", "s", "--out", b / "t0"]),
        ("configs", "storage URL with a password, unreachable", ["tune", b / "tune-ok.yaml", "--study", "s", "--out", b / "t1", "--storage", url]),
        *_run_cases(b, data, run, cfg),
    ]
    # fmt: on


def _run_cases(b: Path, data: Path, run: Path, cfg: Path) -> list[tuple[str, str, list]]:
    no_pose = _copy(run, b / "run-nopose")
    (no_pose / "pose.safetensors").unlink()
    cut = _copy(run, b / "run-cut")
    w = (cut / "pose.safetensors").read_bytes()
    (cut / "pose.safetensors").write_bytes(w[: len(w) // 3])
    images, tiny = data / "lightbox" / "images", ["-c", cfg, "--no-progress"]
    # fmt: off
    return [
        ("run folders", "predict from a folder that is not a run", ["predict", b / "not-a-run", images, "--out", b / "p1"]),
        ("run folders", "train into a folder that is not a run", ["train", data, "--out", b / "not-a-run", *tiny]),
        ("run folders", "run without pose.safetensors: predict", ["predict", no_pose, images, "--out", b / "p2"]),
        ("run folders", "pose.safetensors cut to a third: evaluate", ["evaluate", cut, data, "--out", b / "e2"]),
        ("run folders", "finished run, train again without --overwrite", ["train", data, "--out", run, *tiny]),
        ("run folders", "run folder held by another training process", ["train", data, "--out", b / "held", *tiny]),
        *_onnx_cases(b, run, images),
    ]
    # fmt: on


def _onnx_cases(b: Path, run: Path, images: Path) -> list[tuple[str, str, list]]:
    export = b / "export"
    cmd = [sys.executable, "-m", "satpose", "export", str(run), "--onnx", str(export)]
    done = subprocess.run(cmd, cwd=REPO, env=ENV, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"satpose export failed: {done.stderr[-800:]}")
    cut = _copy(export, b / "export-cut")
    onnx = sorted(cut.glob("*.onnx"))[0]
    onnx.write_bytes(onnx.read_bytes()[:1000])
    missing = _copy(export, b / "export-missing")
    gone = sorted(missing.glob("*.onnx"))[-1]
    gone.unlink()
    bad_info = _copy(export, b / "export-info")
    (bad_info / "satpose_export.json").write_text("{")
    # fmt: off
    return [
        ("ONNX folders", f"{onnx.name} cut to 1000 bytes: predict", ["predict", cut, images, "--out", b / "o1"]),
        ("ONNX folders", f"{gone.name} missing: predict", ["predict", missing, images, "--out", b / "o2"]),
        ("ONNX folders", "satpose_export.json not JSON: predict", ["predict", bad_info, images, "--out", b / "o3"]),
    ]
    # fmt: on


def _held(base: Path) -> Callable[[], None]:
    """A process holding ``base/held``'s training lock; returns how to stop it."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(base / "held")], cwd=REPO, env=ENV, stdout=subprocess.PIPE
    )
    assert proc.stdout is not None
    proc.stdout.readline()
    return lambda: (os.kill(proc.pid, signal.SIGKILL), proc.wait())


def bad_input_rows(base: Path, data: Path, run: Path, cfg: Path) -> list[tuple[str, str, int, str]]:
    """Every case's (kind, input, exit code, message)."""
    rows = []
    stop = _held(base)
    try:
        for kind, what, args in _cases(base, data, run, cfg):
            cmd = [sys.executable, "-m", "satpose", *map(str, args)]
            proc = subprocess.run(
                cmd, cwd=REPO, env=ENV, capture_output=True, text=True, timeout=600
            )
            rows.append((kind, what, proc.returncode, _message(proc, base)))
    finally:
        stop()
    return rows
