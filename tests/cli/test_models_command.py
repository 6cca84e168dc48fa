"""``satpose models``: the cards' numbers to 4 significant digits, the commands listed."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from satpose import zoo
from satpose.cli import app
from satpose.cli.models import short_numbers


def test_short_numbers_keeps_names_integers_and_short_numbers():
    assert short_numbers("0.8974928324213002 / 0.9404382821187105") == "0.8975 / 0.9404"
    assert short_numbers("22.206773399752198") == "22.21"
    assert short_numbers("-0.006941253113521802") == "-0.006941"
    assert short_numbers("3 validations, 12073 steps, 6838.9 s") == (
        "3 validations, 12073 steps, 6839 s"
    )
    for kept in ("0.07", "937 of 1000", "1.4 times", "v1.2.3", "960x600", "1e-3", "0.1234"):
        assert short_numbers(kept) == kept


def test_models_prints_four_significant_digits_and_the_commands(tmp_path, monkeypatch):
    from satpose.config import load_preset

    monkeypatch.setattr(zoo, "ZOO_DIR", tmp_path)
    d = tmp_path / "tango-x"
    d.mkdir()
    (d / "config.yaml").write_text(load_preset("quick").to_yaml())
    for f in ("detector.safetensors", "pose.safetensors"):
        (d / f).write_bytes(b"")
    card = {
        "summary": "a test model",
        "commands": ["satpose train data --out run", "satpose ship run tango-x"],
        "detector training": "3 validations, 12073 steps, 6838.9 s",
        "metrics": {
            "IoU mean / median": "0.8974928324213002 / 0.9404382821187105",
            "fused: median rotation error (deg)": "1.6065798493487762",
            "keypoints: images with a PnP pose": "937 of 1000",
        },
    }
    (d / zoo.CARD).write_text(json.dumps(card))
    res = CliRunner().invoke(app, ["models"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert "  IoU mean / median: 0.8975 / 0.9404" in lines
    assert "  fused: median rotation error (deg): 1.607" in lines
    assert "  keypoints: images with a PnP pose: 937 of 1000" in lines
    assert "  detector training: 3 validations, 12073 steps, 6839 s" in lines
    i = lines.index("  commands:")
    assert lines[i + 1 : i + 3] == [
        "    satpose train data --out run",
        "    satpose ship run tango-x",
    ]
    assert "0.8974928324213002" not in res.output
    raw = json.loads(CliRunner().invoke(app, ["models", "--json"]).output)
    assert raw["tango-x"]["metrics"] == card["metrics"]  # the card as stored


def test_models_names_each_model_s_spacecraft(tmp_path, monkeypatch):
    from satpose.config import load_preset

    monkeypatch.setattr(zoo, "ZOO_DIR", tmp_path)
    cards = {
        "pinwheel-x": {"spacecraft": {"name": "pinwheel", "keypoints": 12, "identity": "ab"}},
        "tango-x": {"summary": "made before cards named their object"},
    }
    for name, card in cards.items():
        d = tmp_path / name
        d.mkdir()
        (d / "config.yaml").write_text(load_preset("quick").to_yaml())
        for f in ("detector.safetensors", "pose.safetensors"):
            (d / f).write_bytes(b"")
        (d / zoo.CARD).write_text(json.dumps(card))
    res = CliRunner().invoke(app, ["models"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert "  spacecraft: pinwheel (12 keypoints)" in lines
    assert "  spacecraft: tango (11 keypoints)" in lines  # no entry, no spacecraft.json
