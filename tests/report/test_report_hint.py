"""``satpose report`` before ``satpose evaluate``: the error gives the full command to
run, with the run's dataset (from dataset.json) and split, and that command works."""

from __future__ import annotations

import json
import re
import shlex
import shutil

import pytest

from satpose.errors import SatposeError
from satpose.report.inputs import evaluate_command
from satpose.report.report import build_report


def test_the_hint_without_the_dataset_at_hand(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "dataset.json").write_text(json.dumps({"path": str(tmp_path / "gone")}))
    with pytest.raises(SatposeError) as err:
        build_report(run)
    assert f"(run `satpose evaluate {run} DATA` first)" in str(err.value)
    with pytest.raises(SatposeError) as err:
        build_report(run, split="lightbox_test")
    assert f"(run `satpose evaluate {run} DATA --split lightbox_test` first)" in str(err.value)
    spaced = tmp_path / "my run"
    assert evaluate_command(spaced, "test") == f"satpose evaluate '{spaced}' DATA --split test"


def test_the_hint_is_a_command_that_writes_what_the_report_reads(tiny_run, tmp_path):
    pytest.importorskip("torch")
    from satpose.cli import app

    data, source = tiny_run
    run = tmp_path / "run"
    shutil.copytree(source, run, ignore=shutil.ignore_patterns("eval", "report"))
    with pytest.raises(SatposeError) as err:
        build_report(run, split="synthetic_validation")
    hint = re.search(r"\(run `(.+)` first\)", str(err.value))[1]
    assert hint == f"satpose evaluate {run} {data.resolve()} --split synthetic/validation"
    with pytest.raises(SatposeError) as err:
        build_report(run)  # no split named: the one evaluate scores by default
    assert f"{data.resolve()} --split synthetic/validation` first" in str(err.value)
    words = shlex.split(hint)
    assert words[:2] == ["satpose", "evaluate"]
    assert app(words[1:], standalone_mode=False) in (0, None)
    files = build_report(run, split="synthetic_validation")
    assert files.html.is_file()
