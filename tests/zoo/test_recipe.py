"""The shipped model's card lists exactly the commands its recipe script runs."""

from __future__ import annotations

import json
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


#: A satpose that only makes the folders its command would write.
STUB = """cmd=$1; shift
[ "$cmd" != render ] || mkdir -p "$1"
while [ $# -gt 0 ]; do [ "$1" != --out ] || mkdir -p "$2"; shift; done
"""


def _fine_tune(tmp_path: Path, **env_vars: str) -> list[str]:
    """scripts/fine_tune_spacecraft.sh run for real with a satpose that does nothing
    but make its output folders: the commands it records in OUT/commands.txt."""
    from satpose.geometry import Camera

    data = tmp_path / "data"
    data.mkdir(exist_ok=True)
    cam = Camera.speed().scaled(960, 600).to_json_dict()
    (data / "camera.json").write_text(json.dumps(cam, indent=1))
    (tmp_path / "stub.sh").write_text(STUB)
    env = {**os.environ, "SATPOSE": f"bash {tmp_path / 'stub.sh'}", **env_vars}
    subprocess.run(
        ["bash", str(ROOT / "scripts" / "fine_tune_spacecraft.sh"), str(data), str(tmp_path / "w")],
        env=env, capture_output=True, text=True, check=True, cwd=ROOT,
    )  # fmt: skip
    return (tmp_path / "w" / "commands.txt").read_text().splitlines()


def test_a_stage_made_by_hand_is_recorded_as_it_was_made(tmp_path):
    first = _fine_tune(tmp_path)
    crops = tmp_path / "w" / "crops160"
    # each finished stage keeps the command that made it
    assert (crops / ".done").read_text().strip() == first[0]
    # crops of the dataset's object, at its image size
    data = tmp_path / "data"
    assert f"--crops 72000 --crop-size 160 --spacecraft {data} --size 960x600" in first[0]
    by_hand = "satpose render crops160 --crops 72000 --crop-size 160 --seed 2911"
    (crops / ".done").write_text(by_hand + "\n")
    again = _fine_tune(tmp_path)
    assert again[0] == by_hand and again[1:] == first[1:]
    (crops / ".done").write_text("")  # an empty .done: the recipe's own command
    assert _fine_tune(tmp_path) == first


def test_the_recipe_cuts_its_crops_from_the_data_with_crops_0(tmp_path):
    commands = _fine_tune(tmp_path, CROPS="0")
    assert f"render crops160 --cut-from {tmp_path / 'data'} --crop-size 160" in commands[0]
    (tmp_path / "data" / "camera.json").unlink()  # no image size to render crops at
    args = ["bash", str(ROOT / "scripts" / "fine_tune_spacecraft.sh"), str(tmp_path / "data")]
    res = subprocess.run([*args, str(tmp_path / "w2")], capture_output=True, text=True)
    assert res.returncode == 2 and "camera.json: no image size" in res.stderr
