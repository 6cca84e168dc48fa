"""Before the first step: every image checked (one message listing the bad ones, or
skipped with a count), and one process per run folder (a second is refused, naming the
first)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")

from satpose.data.example import write_example_dataset  # noqa: E402
from satpose.errors import SatposeError  # noqa: E402
from satpose.locks import FolderLocked, folder_lock  # noqa: E402

HOLD = (
    "import sys, time\n"
    "from satpose.locks import folder_lock\n"
    "with folder_lock(sys.argv[1], 'training into', part='train'):\n"
    "    print('held', flush=True)\n"
    "    time.sleep(120)\n"
)


@pytest.fixture(scope="module")
def clean_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("ds")
    return write_example_dataset(root, layout="speedplus", n_train=5, n_test=2, size=(128, 80))


def _damaged_copy(src: Path, dst: Path) -> tuple[Path, Path]:
    """The dataset with one truncated training JPEG and one garbage validation image."""
    from satpose.data.layout import Dataset

    shutil.copytree(src, dst)
    ds = Dataset.open(dst)
    train = ds.split("synthetic/train")
    truncated = train.image_path(train.labels[1])
    data = truncated.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])  # libjpeg decodes this with a warning
    val = ds.split("synthetic/validation")
    garbage = val.image_path(val.labels[0])
    garbage.write_bytes(b"<html>not found</html>")
    return truncated, garbage


def test_bad_images_are_listed_before_the_first_step(clean_data, tmp_path, tiny_config):
    from satpose.training.api import train

    data = tmp_path / "ds"
    truncated, garbage = _damaged_copy(clean_data, data)
    out = tmp_path / "run"
    with pytest.raises(SatposeError) as err:
        train(data, out, tiny_config(), progress=False)
    text = str(err.value)
    assert "2 of 7 training / validation images cannot be used" in text
    assert f"{truncated}: truncated JPEG" in text and f"{garbage}: not a JPEG" in text
    assert "--skip-bad-images" in text
    assert not out.exists()  # nothing written, no step taken


def test_skip_bad_images_trains_without_them(clean_data, tmp_path, tiny_config):
    from satpose.training.api import train

    data = tmp_path / "ds"
    truncated, garbage = _damaged_copy(clean_data, data)
    out = tmp_path / "run"
    res = train(data, out, tiny_config(**{"optim.epochs": 1}), progress=False, skip_bad_images=True)
    assert res.steps == 2  # 4 usable training images, batches of 2
    record = json.loads((out / "dataset.json").read_text())
    assert record["n_train"] == 4 and record["n_val"] == 1
    skipped = {s["file"]: s["reason"] for s in record["skipped_images"]}
    assert set(skipped) == {str(truncated), str(garbage)}
    assert "truncated" in skipped[str(truncated)]


def _holder(folder: Path) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def test_second_run_into_a_folder_is_refused_naming_the_first(clean_data, tmp_path, tiny_config):
    from satpose.training.api import train_run

    out = tmp_path / "run"
    proc = _holder(out)
    try:
        with pytest.raises(FolderLocked) as err:
            train_run(clean_data, out, tiny_config(), progress=False)
        text = str(err.value)
        assert f"{out}: another process is training into it (pid {proc.pid} on " in text
        assert "-c" in text  # the holder's command line
        assert not (out / "config.yaml").exists()  # refused before writing anything
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    # a holder killed with SIGKILL leaves no lock behind
    with folder_lock(out, "training into", part="train"):
        assert not (out / "config.yaml").exists()
