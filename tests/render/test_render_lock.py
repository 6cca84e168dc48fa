"""One render per dataset: a second render into a dataset being written is refused with a
message naming the process writing it; shards of one render share the folder."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from satpose.locks import FolderLocked, locked_dataset

HOLD = (
    "import sys, time\n"
    "from satpose.locks import dataset_lock\n"
    "shard = tuple(map(int, sys.argv[2].split('/'))) if sys.argv[2] != 'all' else None\n"
    "with dataset_lock(sys.argv[1], shard):\n"
    "    print('held', flush=True)\n"
    "    time.sleep(120)\n"
)


def _holder(folder: Path, part: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(folder), part], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def _stop(proc: subprocess.Popen) -> None:
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()


def test_second_render_is_refused_naming_the_first(tmp_path):
    from satpose.render import render_dataset

    out = tmp_path / "ds"
    proc = _holder(out, "all")
    try:
        with pytest.raises(FolderLocked) as err:
            render_dataset(out, n_train=2, n_test=0, size=(64, 40), progress=False)
        assert f"{out}: another process is rendering it (pid {proc.pid} on " in str(err.value)
        assert not (out / "camera.json").exists()  # refused before writing anything
    finally:
        _stop(proc)


def test_shards_of_one_render_share_the_dataset(tmp_path):
    calls = []

    @locked_dataset
    def render(out: Path, *, shard: tuple[int, int] | None = None) -> None:
        calls.append(shard)

    out = tmp_path / "ds"
    proc = _holder(out, "1/2")
    try:
        render(out, shard=(2, 2))  # the other shard of the same render: allowed
        with pytest.raises(FolderLocked, match=f"pid {proc.pid}"):
            render(out)  # the whole render overlaps shard 1/2
        with pytest.raises(FolderLocked, match=f"pid {proc.pid}"):
            render(out, shard=(1, 2))  # the same shard twice
        with pytest.raises(FolderLocked, match=f"pid {proc.pid}"):
            render(out, shard=(1, 3))  # a shard of another split of the work
    finally:
        _stop(proc)
    render(out)  # a killed holder leaves no lock behind
    assert calls == [(2, 2), None]
