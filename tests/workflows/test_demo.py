"""`satpose demo` end to end at a tiny size: render, train, evaluate, report; a rerun
reuses every finished step."""

from __future__ import annotations

import json
import re

import pytest

from satpose.errors import SatposeError
from satpose.workflows.demo import STATE_FILE, run_demo


@pytest.mark.slow
def test_tiny_demo_runs_end_to_end_and_resumes(tmp_path):
    out = tmp_path / "demo"
    lines: list[str] = []
    res = run_demo(out, tiny=True, echo=lines.append)
    text = "\n".join(lines)
    for step in ("[1/4] rendering", "[2/4] training", "[3/4] evaluating", "[4/4] writing"):
        assert step in text
    assert res.report.is_file() and res.report == out / "run" / "report" / "report.html"
    assert (out / "data" / "test.json").is_file()
    metrics = json.loads((out / "run" / "eval" / "test" / "metrics.json").read_text())
    assert metrics["n"] == 4 and res.metrics == metrics
    # the printed Table II is the evaluated one
    shown = re.search(r"mean rotation error \(deg\)\s+([0-9.]+)", text)
    assert shown and float(shown.group(1)) == pytest.approx(
        metrics["table2"]["mean_rot_deg"], abs=1e-4
    )
    assert f"report: {res.report}" in text
    assert (out / "contact_sheet.png").stat().st_size > 0
    html = res.report.read_text()
    assert "Table II" in html and "gallery_worst" in html
    state = json.loads((out / STATE_FILE).read_text())
    assert set(state["done"]) == {"render", "train", "evaluate", "report"}

    again: list[str] = []
    run_demo(out, tiny=True, echo=again.append)
    assert all("already" in line for line in again[:4]), again[:4]


@pytest.mark.parametrize(
    ("held", "says"),
    [
        ({"name": "full"}, "holds a 'full' demo at unknown size"),
        ({"name": "tiny", "size": [999, 99]}, "holds a 'tiny' demo at 999x99"),
    ],
)
def test_demo_refuses_a_folder_of_another_size(tmp_path, held, says):
    (tmp_path / STATE_FILE).write_text(json.dumps({"size": held, "done": {}}))
    with pytest.raises(SatposeError, match=says):
        run_demo(tmp_path, tiny=True, echo=lambda _m: None)


def test_a_fine_tune_of_the_shipped_model_keeps_its_input_sizes():
    import yaml

    from satpose.config import apply_overrides, load_preset
    from satpose.workflows.demo import SHIPPED
    from satpose.zoo import resolve_run, weights_sizes

    raw = yaml.safe_load((resolve_run(SHIPPED) / "config.yaml").read_text())["model"]
    kept = weights_sizes(SHIPPED)
    cfg = apply_overrides(load_preset("quick"), kept)
    assert list(cfg.model.pose.input_size) == raw["pose"]["input_size"]
    assert cfg.model.detector.refine_scale == raw["detector"]["refine_scale"]
