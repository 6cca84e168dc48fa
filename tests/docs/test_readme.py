"""The README a newcomer reads: short, its numbers from docs/results.md (written by
bench/results.py from docs/results/*.json), its commands real, the environment's
activation said; bench/results.py writes "not measured yet" for a missing file and
a file's own numbers otherwise."""

from __future__ import annotations

import importlib.util
import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
PAGE = ROOT / "docs" / "results.md"
NUMBER = re.compile(r"\d+(?:,\d{3})*(?:\.\d+)?")
BLOCK = re.compile(r"<!-- results:([a-z0-9_-]+) -->\n(.*?)<!-- /results:\1 -->", re.S)
FENCE = re.compile(r"^```[a-z]*\n(.*?)^```", re.S | re.M)
INLINE = re.compile(r"`([^`\n]+)`")
SUBCOMMAND = re.compile(r"\bsatpose\s+([a-z][a-z0-9_-]*)")


@pytest.fixture(scope="module")
def results():
    """bench/results.py as a module."""
    spec = importlib.util.spec_from_file_location("bench_results", ROOT / "bench" / "results.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(spec.name, None)


def numbers(text: str) -> set[str]:
    return {n.replace(",", "") for n in NUMBER.findall(text)}


def blocks(text: str) -> dict[str, str]:
    return dict(BLOCK.findall(text))


def code_of(text: str) -> list[str]:
    """Fenced code blocks and inline code spans of a Markdown text."""
    fenced = FENCE.findall(text)
    prose = FENCE.sub("", text)
    return [*fenced, *INLINE.findall(prose)]


def test_readme_is_at_most_200_lines():
    n = len(README.read_text().splitlines())
    assert n <= 200, f"README.md has {n} lines (at most 200: move detail to docs/)"


def test_readme_results_blocks_hold_only_numbers_of_the_results_page():
    found = blocks(README.read_text())
    assert {"shipped", "demo"} <= set(found), f"README's marked blocks: {sorted(found)}"
    page = numbers(PAGE.read_text())
    for name, body in found.items():
        missing = numbers(body) - page
        assert not missing, f"README block {name!r}: {sorted(missing)} not in docs/results.md"


def test_readme_and_results_page_are_what_bench_results_writes(results):
    # after adding or rerunning a docs/results/*.json: python bench/results.py
    assert results.main(["--check"]) == 0


def test_every_satpose_subcommand_in_the_readme_exists():
    from satpose.cli import app

    real = {c.name for c in app.registered_commands}
    named = {m for code in code_of(README.read_text()) for m in SUBCOMMAND.findall(code)}
    assert len(named) >= 8, f"too few commands found in the README's code: {sorted(named)}"
    assert named <= real, f"not satpose subcommands: {sorted(named - real)}"


def test_readme_says_to_activate_the_environment():
    text = README.read_text()
    code = "\n".join(code_of(text))
    assert "source .venv/bin/activate" in code, "no `source .venv/bin/activate` in its code"
    prose = FENCE.sub("", text)
    assert re.search(r"[Aa]ctivate `?\.venv`?", prose), "the prose never says to activate .venv"


def test_readme_names_optuna_dashboard_only_with_its_install():
    text = README.read_text()
    if "optuna-dashboard" in text:
        assert "pip install optuna-dashboard" in text


# -- bench/results.py -----------------------------------------------------------------------
def _run(results, tmp_path: Path, *extra: str) -> tuple[str, str]:
    readme = tmp_path / "README.md"
    if not readme.is_file():
        readme.write_text(
            "# x\n<!-- results:demo -->\nold\n<!-- /results:demo -->\n"
            "<!-- results:shipped -->\nold 9.99\n<!-- /results:shipped -->\nend\n"
        )
    page = tmp_path / "results.md"
    args = ["--results", str(tmp_path / "res"), "--page", str(page), "--readme", str(readme)]
    assert results.main([*args, *extra]) == 0
    return page.read_text(), readme.read_text()


def test_missing_files_are_not_measured_yet(results, tmp_path):
    (tmp_path / "res").mkdir()
    page, readme = _run(results, tmp_path, "--card", str(tmp_path / "no-card.json"))
    for s in results.SECTIONS:
        want = f"not measured yet: run `python bench/results.py --run --only {s.name}`"
        assert want in page, s.name
    got = blocks(readme)
    assert "not measured yet" in got["demo"] and "not measured yet" in got["shipped"]
    assert "9.99" not in readme and readme.endswith("end\n")
    # the only numbers in a block without its file are those of the command to run
    assert not numbers(got["demo"]), got["demo"]


def test_the_card_is_shown_labelled_when_no_measurement_exists(results, tmp_path):
    (tmp_path / "res").mkdir()
    card = tmp_path / "card.json"
    card.write_text(
        json.dumps(
            {
                "metrics": {
                    "evaluated on": "10 images of a test set",
                    "IoU mean / median": "0.7111 / 0.7222",
                    "fused: median rotation error (deg)": "4.321",
                    "fused: median relative translation error": "0.0333",
                    "fused: share of rotation errors over 90 deg": "0.2",
                    "keypoints: median rotation error (deg)": "3.111",
                    "keypoints: images with a PnP pose": "7 of 10",
                }
            }
        )
    )
    page, readme = _run(results, tmp_path, "--card", str(card))
    shipped = blocks(readme)["shipped"]
    assert "As recorded in tango-quick's model card" in shipped
    assert "not measured yet" in shipped
    for s in ("4.32 deg", "3.33 %", "20.0 %", "3.11 deg", "7 of 10", "0.7111 / 0.7222"):
        assert s in shipped and s in page, s


def _fake_metrics() -> dict:
    """A small metrics.json of `satpose evaluate`, numbers chosen to be found again."""

    def s(rot, flips, t_rel, **kw):
        t2 = {"mean_iou": 0.8123, "median_iou": 0.9234, "mean_rot_deg": 11.5}
        t2 |= {"median_rot_deg": rot, "mean_t_m": 0.4567, "median_t_m": 0.0678}
        out = {"n": 9, "table2": t2, "speed_score": 0.34567, "speedplus_score": 0.3456}
        return out | {"share_rot_over_90": flips, "median_t_rel": t_rel, **kw}

    m = s(3.21, 0.123, 0.0456)
    m["methods"] = {
        "transformer": s(25.5, 0.25, 0.0888),
        "keypoints": s(2.87, 0.05, 0.0345, n_found=7, n_images=9),
        "fused": s(3.21, 0.123, 0.0456),
    }
    m["method_counts"] = {"fused": 7, "transformer": 2}
    return m


def test_a_metrics_file_gives_its_own_numbers(results, tmp_path):
    res = tmp_path / "res"
    res.mkdir()
    (res / "tango-quick-test9001.json").write_text(json.dumps(_fake_metrics()))
    (res / "demo.json").write_text(json.dumps(_fake_metrics()))
    page, readme = _run(results, tmp_path)
    got = blocks(readme)
    shipped_page = page.split("## tango-quick as recorded")[0]
    for s in ("3.21 deg", "12.3 %", "4.56 %", "2.87 deg", "7 of 9", "25.50 deg", "0.34567"):
        assert s in got["shipped"] and s in shipped_page, s
    assert "not measured yet" not in got["shipped"]
    # the demo's block is what `satpose demo` prints: Table II from its metrics.json
    for s in ("Table II on 9 synthetic test images", "0.8123", "11.5000", "0.0678", "0.34567"):
        assert s in got["demo"], s
    assert numbers(got["demo"]) <= numbers(page)
    check = ["--check", "--results", str(res), "--page", str(tmp_path / "results.md")]
    check += ["--readme", str(tmp_path / "README.md")]
    assert results.main(check) == 0
    (res / "demo.json").write_text(json.dumps(_fake_metrics() | {"n": 8}))
    assert results.main(check) == 1  # a changed file: the page and README are stale


def test_domains_and_onnx_files_give_their_numbers(results, tmp_path):
    res = tmp_path / "res"
    res.mkdir()
    row = {"domain": "heldout", "background": "earth", "n": 100, "speed_score": 0.4321}
    row |= {"ratio": 1.87, "median_iou": 0.8456, "median_rot_deg": 2.345}
    row |= {"share_rot_over_90": 0.061, "median_t_rel": 0.0123}
    domains = {"model": "tango-quick", "n": 200, "size": "960x600", "seed": 7100, "rows": [row]}
    (res / "domains-tango-quick.json").write_text(json.dumps(domains))
    printed = (
        "images 1920x1200, batch 1, 2 threads, 40 timed runs after 5 warm-up; torch 2.14.1\n"
        "  pytorch-eager  median   21.80 ms/image  p90   23.10 ms  (detector 9.0 ms, ...)\n"
        "  onnxruntime    median   14.73 ms/image  p90   15.20 ms  (detector 5.0 ms, ...)\n"
        "speed-up ONNX Runtime vs eager: 1.48x (target >= 1.5x: NOT met); ONNX Runtime "
        "14.7 ms/image (target <= 50 ms: met)\n"
    )
    onnx = results.parse_onnx(printed)
    assert onnx["speedup"] == 1.48 and onnx["onnxruntime_ms"] == 14.73
    (res / "onnx.json").write_text(json.dumps(onnx))
    page, _ = _run(results, tmp_path, "--no-readme")
    want = (
        "| heldout | earth | 100 | 0.4321 | 1.87 | 0.8456 | 2.35 deg | 6.1 % | 1.23 % |",
        "1.48x (target >= 1.5x: NOT met)",
        "Speed-up of ONNX Runtime over PyTorch eager: 1.48x",
    )
    for s in want:
        assert s in page, s
    with pytest.raises(ValueError):
        results.parse_onnx("export (dynamo): 30.1 s\n")


def test_a_readme_without_the_markers_is_refused(results):
    with pytest.raises(ValueError, match="results:shipped"):
        results.fill_readme("# no markers\n", {"shipped": ["x"]})


def test_run_copies_a_commands_result_with_how_it_was_made(results, tmp_path):
    work, res = tmp_path / "work", tmp_path / "res"
    write = "import json, sys; open(sys.argv[1], 'w').write(json.dumps({'n': 3}))"
    section = results.Section(
        "fake",
        "A fake section",
        "fake.json",
        "about",
        lambda w: [[sys.executable, "-c", write, str(w / "out.json")]],
        lambda w: w / "out.json",
        lambda d: [f"n = {d['n']}"],
    )
    results.run_section(section, work, res)
    got = json.loads((res / "fake.json").read_text())
    assert got["n"] == 3 and got["_made_by"]["wall_s"] >= 0
    assert got["_made_by"]["commands"][0].startswith("python -c ")
    printing = results.Section(
        "printing",
        "A section whose command prints its result",
        "printed.json",
        "about",
        lambda w: [[sys.executable, "-c", "print('speed-up ONNX Runtime vs eager: 2.50x')"]],
        lambda w: w / "unused",
        lambda d: [],
        parse=results.parse_onnx,
    )
    results.run_section(printing, work, res)
    assert json.loads((res / "printed.json").read_text())["speedup"] == 2.5


def test_a_result_file_names_no_folder_of_the_machine_that_made_it(tmp_path, results):
    mod = results
    work = tmp_path / "runs" / "results"
    data = {"dataset": f"{work}/demo/data", "rows": [{"path": str(work)}], "n": 3}
    clean = mod._without_paths(data, work)
    assert clean == {"dataset": "results/demo/data", "rows": [{"path": "results"}], "n": 3}
    assert str(tmp_path) not in json.dumps(clean)
