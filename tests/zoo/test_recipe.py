"""The shipped model's card lists exactly the commands its recipe script runs."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _dry_run(tmp_path: Path) -> list[str]:
    env = {**os.environ, "WORK": str(tmp_path / "work"), "DRY": "1"}
    out = subprocess.run(
        ["bash", str(ROOT / "scripts" / "train_tango_quick.sh")],
        env=env, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return [line for line in out.splitlines() if line.startswith("satpose ")]


def test_the_card_lists_the_recipe_s_commands(tmp_path):
    from satpose.zoo import shipped_models

    (model,) = [m for m in shipped_models() if m.name == "tango-quick"]
    commands = _dry_run(tmp_path)
    assert commands and commands == model.card["commands"]
    # every stage's config exists, and every training stage resumes (no --overwrite)
    for c in commands:
        if " --config " in c:
            assert (ROOT / c.split(" --config ")[1].split()[0]).is_file(), c
        if c.startswith("satpose train "):
            assert "--overwrite" not in c


def test_a_stopped_recipe_skips_its_finished_stages(tmp_path):
    first = _dry_run(tmp_path)
    (tmp_path / "work" / "kp128").mkdir(parents=True)
    (tmp_path / "work" / "kp128" / ".done").write_text("")
    again = _dry_run(tmp_path)
    assert [c for c in first if "--out kp128" in c] and not [c for c in again if "--out kp128" in c]
    assert len(again) == len(first) - 1
