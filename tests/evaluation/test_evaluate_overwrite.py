"""``satpose evaluate`` never loses an earlier result: a folder that holds one is refused
before any image is scored, with a one-line error suggesting --out or --overwrite."""

from __future__ import annotations

import json
import shutil
import sys

import pytest

pytest.importorskip("torch")
pytest.importorskip("timm")

from satpose.errors import SatposeError  # noqa: E402


def _marked(path) -> None:
    doc = json.loads(path.read_text())
    path.write_text(json.dumps(doc | {"marker": "earlier result"}))


def test_an_earlier_result_is_kept_unless_overwrite(tiny_run, tmp_path, monkeypatch, capsys):
    from satpose.cli import app, main

    data, source = tiny_run
    run = tmp_path / "run"
    shutil.copytree(source, run, ignore=shutil.ignore_patterns("eval", "report"))
    args = ["evaluate", str(run), str(data), "--split", "validation"]
    assert app(args, standalone_mode=False) in (0, None)
    metrics = run / "eval" / "synthetic_validation" / "metrics.json"
    _marked(metrics)

    import satpose.inference.load as load

    def no_scoring(*a, **k):
        raise AssertionError("the networks were loaded")

    monkeypatch.setattr(load, "load_pipeline", no_scoring)  # refused before scoring
    with pytest.raises(SatposeError, match="holds an earlier result") as err:
        app(args, standalone_mode=False)
    msg = str(err.value)
    assert msg.startswith(str(metrics.parent)) and "\n" not in msg
    assert "--out DIR" in msg and "--overwrite" in msg
    assert json.loads(metrics.read_text())["marker"] == "earlier result"
    capsys.readouterr()
    monkeypatch.setattr(sys, "argv", ["satpose", *args])
    monkeypatch.delenv("SATPOSE_DEBUG", raising=False)
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1
    # an explicit --out that holds a result: the same
    out = ["--out", str(metrics.parent)]
    with pytest.raises(SatposeError, match="give another --out DIR to keep it"):
        app([*args, *out], standalone_mode=False)
    monkeypatch.undo()

    assert app([*args, "--overwrite"], standalone_mode=False) in (0, None)
    assert "marker" not in json.loads(metrics.read_text())
    # the library keeps its callers' behaviour (the demo re-evaluates into one folder)
    from satpose.evaluation.evaluate import evaluate_run

    evaluate_run(run, data, split="validation", progress=False)


def test_evaluate_help_says_what_happens_to_an_earlier_result():
    from typer.testing import CliRunner

    from satpose.cli import app

    res = CliRunner().invoke(app, ["evaluate", "--help"], terminal_width=200)
    text = " ".join(res.output.split())
    assert res.exit_code == 0 and "--overwrite" in text
    assert "An earlier result in the output folder is never replaced silently" in text
