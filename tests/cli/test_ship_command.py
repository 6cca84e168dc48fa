"""``satpose ship``: the shipped model's folder and card (with the exact ``commands``),
``--help``, and one-line errors; the former ``python -m satpose.zoo.ship`` points to it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from satpose import zoo
from satpose.cli import app

METRICS = {
    "n": 3,
    "dataset": "/data/renders/test_s1",
    "split": "test",
    "table2": {"mean_iou": 0.8974928324213002, "median_iou": 0.9404382821187105,
               "median_rot_deg": 22.206773399752198},
    "median_t_rel": 0.031857649831969426,
    "share_rot_over_90": 0.07,
}  # fmt: skip

COMMANDS = """\
# how it was made
satpose render data/r --train 20 --size 960x600 --seed 2001
satpose train data/r --preset quick \\
    --out runs/r --set optim.lr=4e-3

satpose evaluate runs/r data/t --split test
"""


def fake_run(folder: Path) -> Path:
    """A finished run folder's files (the networks' bytes are only copied)."""
    from satpose.config import load_preset

    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(load_preset("quick").to_yaml())
    for kind in ("detector", "pose"):
        (folder / f"{kind}.safetensors").write_bytes(kind.encode())
    (folder / "dataset.json").write_text(json.dumps({"path": "/data/renders/r", "layout": "speed"}))
    (folder / "history.csv").write_text("step,time_s\n10,1.5\n20,3.25\n")
    return folder


def test_ship_writes_the_card_with_its_commands(tmp_path, monkeypatch):
    from satpose.zoo.ship import missing_commands

    monkeypatch.setattr(zoo, "ZOO_DIR", tmp_path / "zoo")
    run = fake_run(tmp_path / "run")
    (tmp_path / "commands.txt").write_text(COMMANDS)
    (tmp_path / "metrics.json").write_text(json.dumps(METRICS))
    args = ["ship", str(run), "tango-x", "--summary", "a test model", "--data", "20 renders",
            "--command", "see commands", "--commands", str(tmp_path / "commands.txt"),
            "--metrics", str(tmp_path / "metrics.json")]  # fmt: skip
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    folder = tmp_path / "zoo" / "tango-x"  # the default destination
    assert res.output.strip() == f"wrote {folder}"
    card = json.loads((folder / zoo.CARD).read_text())
    assert card["commands"] == [
        "satpose render data/r --train 20 --size 960x600 --seed 2001",
        "satpose train data/r --preset quick --out runs/r --set optim.lr=4e-3",
        "satpose evaluate runs/r data/t --split test",
    ]
    assert (card["summary"], card["data"], card["command"]) == (
        "a test model",
        "20 renders",
        "see commands",
    )
    assert card["training"] == "2 validations, 20 steps, 3.25 s"
    assert card["metrics"]["evaluated on"] == "3 images of test_s1 (test)"
    assert (folder / "pose.safetensors").read_bytes() == b"pose"
    assert json.loads((folder / "dataset.json").read_text())["path"] == "r"
    assert [m.name for m in zoo.shipped_models()] == ["tango-x"]

    # a training script checked against the card: line breaks and spacing aside
    script = "#!/bin/sh\nset -e\n" + COMMANDS.replace("--preset quick", "--preset   quick")
    assert missing_commands(card, script) == []
    assert missing_commands(card, script.replace("--seed 2001", "--seed 7")) == [
        card["commands"][0]
    ]
    # --dest elsewhere
    res = CliRunner().invoke(app, ["ship", str(run), "tango-y", "--dest", str(tmp_path / "y")])
    assert res.exit_code == 0, res.output
    assert "commands" not in json.loads((tmp_path / "y" / zoo.CARD).read_text())


def test_ship_help_lists_its_options():
    res = CliRunner().invoke(app, ["ship", "--help"], terminal_width=200)
    assert res.exit_code == 0
    for opt in ("--data", "--command", "--commands", "--metrics", "--detector-from", "--dest"):
        assert opt in res.output, opt


def _main(monkeypatch, capsys, *args: str) -> tuple[int, str]:
    from satpose.cli import main

    monkeypatch.setattr(sys, "argv", ["satpose", *args])
    monkeypatch.delenv("SATPOSE_DEBUG", raising=False)
    with pytest.raises(SystemExit) as e:
        main()
    return int(e.value.code), capsys.readouterr().err.strip()


def test_ship_errors_are_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(zoo, "ZOO_DIR", tmp_path / "zoo")
    run = fake_run(tmp_path / "run")
    (tmp_path / "list.json").write_text("[1, 2]")
    (tmp_path / "empty.txt").write_text("# nothing\n\n")
    cases = [
        (["ship", str(tmp_path / "nope"), "m"], f"{tmp_path / 'nope'}: run folder not found"),
        (["ship", str(run), "a/b"], "'a/b': a model's name is one folder name"),
        (["ship", str(run), "m", "--metrics", str(tmp_path / "list.json")],
         "list.json: not a metrics.json of `satpose evaluate`"),
        (["ship", str(run), "m", "--commands", str(tmp_path / "none.txt")],
         "none.txt: cannot read"),
        (["ship", str(run), "m", "--commands", str(tmp_path / "empty.txt")],
         "empty.txt: holds no command lines"),
        (["ship", str(run), "m", "--detector-from", str(tmp_path / "det")],
         f"{tmp_path / 'det'}: run folder not found"),
    ]  # fmt: skip
    for args, want in cases:
        code, err = _main(monkeypatch, capsys, *args)
        assert code == 2 and len(err.splitlines()) == 1 and want in err, (args, err)
    (run / "pose.safetensors").unlink()
    code, err = _main(monkeypatch, capsys, "ship", str(run), "m")
    assert code == 2 and "not a finished run folder (missing pose.safetensors)" in err
    assert not (tmp_path / "zoo").exists()  # nothing written by a refused command


def test_the_former_module_command_points_to_satpose_ship():
    res = subprocess.run(
        [sys.executable, "-m", "satpose.zoo.ship", "RUN", "NAME"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert res.returncode == 1 and "satpose ship" in res.stderr


def test_the_shipped_model_carries_its_spacecraft(tmp_path, monkeypatch, capsys):
    import numpy as np

    from satpose.spacecraft import Spacecraft, builtin, read_spacecraft, write_spacecraft

    monkeypatch.setattr(zoo, "ZOO_DIR", tmp_path / "zoo")
    old = fake_run(tmp_path / "old")  # a run made before spacecraft.json: Tango
    res = CliRunner().invoke(app, ["ship", str(old), "m-old"])
    assert res.exit_code == 0, res.output
    tango = builtin("tango")
    card = json.loads((tmp_path / "zoo" / "m-old" / zoo.CARD).read_text())
    assert card["spacecraft"] == {"name": "tango", "keypoints": 11, "identity": tango.identity}
    assert read_spacecraft(tmp_path / "zoo" / "m-old") == tango

    t = builtin("tango")
    six = Spacecraft("tango6", t.keypoints[:6], t.centre, t.span, t.bounding_radius)
    run = fake_run(tmp_path / "run")
    write_spacecraft(run, six)
    res = CliRunner().invoke(app, ["ship", str(run), "m-six"])
    assert res.exit_code == 0, res.output
    folder = tmp_path / "zoo" / "m-six"
    card = json.loads((folder / zoo.CARD).read_text())
    assert card["spacecraft"] == {"name": "tango6", "keypoints": 6, "identity": six.identity}
    assert read_spacecraft(folder) == six
    np.testing.assert_array_equal(read_spacecraft(folder).keypoints, six.keypoints)
    # a detector from a run of another object: one line, nothing written
    code, err = _main(monkeypatch, capsys, "ship", str(run), "m-mix", "--detector-from", str(old))
    assert code == 2 and len(err.splitlines()) == 1, err
    assert f"{old}: shows 'tango'" in err and "'tango6'" in err
    assert not (tmp_path / "zoo" / "m-mix").exists()
