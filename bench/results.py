"""Every results table of the docs, written from small JSON files in docs/results/.

Each file there is written by one command (the sections below name it); this script
turns them into docs/results.md and rewrites README.md's blocks between marker
comments (``<!-- results:NAME -->`` ... ``<!-- /results:NAME -->``), so that every
number in the README comes from docs/results.md. A missing file gives its section
"not measured yet: run ``COMMAND``", never a number.

    python bench/results.py                  # docs/results.md + README.md from the files
    python bench/results.py --run            # first rerun every command (25+ min, 2 cores)
    python bench/results.py --run --only shipped demo
    python bench/results.py --check          # exit 1 when docs/results.md or README.md is stale
    python bench/results.py --list           # the sections, their files and commands

``--run`` works in ``--work`` (default runs/results/) and copies each command's result
file into docs/results/, adding ``_made_by`` (the command line, its wall time and the
machine's CPU count) to it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"
PAGE = ROOT / "docs" / "results.md"
README = ROOT / "README.md"
CARD = ROOT / "satpose" / "zoo" / "tango-quick" / "card.json"
WORK = Path("runs/results")  # relative to the repository
REGEN = "python bench/results.py"
#: The demo renders its images at this size (satpose.workflows.demo.FULL).
DEMO_SIZE = "960x600"


# -- numbers ------------------------------------------------------------------------------
def _finite(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def num(v, decimals: int) -> str:
    f = _finite(v)
    return "-" if f is None else f"{f:.{decimals}f}"


def deg(v) -> str:
    f = _finite(v)
    return "-" if f is None else f"{f:.2f} deg"


def pct(v, decimals: int = 1) -> str:
    f = _finite(v)
    return "-" if f is None else f"{100.0 * f:.{decimals}f} %"


def count(v) -> str:
    return f"{int(v):,}"


# -- one normalised form of a model's scores (from a metrics.json or a model card) --------
METHOD_ORDER = ("fused", "keypoints", "transformer")
METHOD_LABEL = {
    "fused": "fused (reported): keypoints + PnP, the transformer where PnP finds none",
    "keypoints": "keypoints + PnP alone",
    "transformer": "dual-channel transformer alone (the paper's network; the fallback)",
    "pose": "pose",
}


def scores_from_metrics(m: dict) -> dict:
    """The shipped-model table's values from a ``satpose evaluate`` metrics.json."""
    n = int(m["n"])
    methods = m.get("methods") or {"pose": m}
    rows = {}
    for name, s in methods.items():
        found = (int(s["n_found"]), int(s["n_images"])) if "n_found" in s else (n, n)
        rows[name] = {
            "rot": s["table2"].get("median_rot_deg"),
            "flips": s.get("share_rot_over_90"),
            "t_rel": s.get("median_t_rel"),
            "found": found,
        }
    t2 = m["table2"]
    return {
        "n": n,
        "iou": (t2.get("mean_iou"), t2.get("median_iou")),
        "speed_score": m.get("speed_score"),
        "methods": rows,
    }


def scores_from_card(card: dict) -> dict:
    """The same values from a model card's ``metrics`` (numbers stored as strings)."""
    met = card["metrics"]
    where = met.get("evaluated on", "")
    n_match = re.search(r"\d[\d,]*", where)
    n = int(n_match.group().replace(",", "")) if n_match else None
    rows = {}
    for name in METHOD_ORDER:
        rot = met.get(f"{name}: median rotation error (deg)")
        if rot is None:
            continue
        found_text = met.get(f"{name}: images with a PnP pose", "")
        found = re.match(r"\s*(\d+) of (\d+)", found_text)
        rows[name] = {
            "rot": rot,
            "flips": met.get(f"{name}: share of rotation errors over 90 deg"),
            "t_rel": met.get(f"{name}: median relative translation error"),
            "found": (int(found[1]), int(found[2])) if found else (n, n),
        }
    iou = [p.strip() for p in met.get("IoU mean / median", "").split("/")]
    return {
        "n": n,
        "iou": (iou + [None, None])[:2],
        "speed_score": met.get("SPEED score"),
        "methods": rows,
        "where": where,
    }


def shipped_table(s: dict) -> list[str]:
    """The one results table of the README: a row per pose method, then the box."""
    out = [
        "| pose method | median rotation error | over 90 deg | "
        "median relative translation error | images with a pose |",
        "|---|---|---|---|---|",
    ]
    names = [k for k in METHOD_ORDER if k in s["methods"]] or list(s["methods"])
    for k in names:
        r = s["methods"][k]
        k_found, k_all = r["found"]
        images = count(k_found) if k_found == k_all else f"{count(k_found)} of {count(k_all)}"
        out.append(
            f"| {METHOD_LABEL.get(k, k)} | {deg(r['rot'])} | {pct(r['flips'])} | "
            f"{pct(r['t_rel'], 2)} | {images} |"
        )
    mean, median = s["iou"]
    line = f"Detector box: mean / median IoU {num(mean, 4)} / {num(median, 4)}"
    if _finite(s.get("speed_score")) is not None:
        line += f"; SPEED score {num(s['speed_score'], 5)} (fused)"
    return [*out, "", line + "."]


def group_table(m: dict) -> list[str]:
    """By background and by object size, from a metrics.json (docs/results.md only)."""
    rows = []
    for key, what in (("by_background", "background"), ("by_size", "size")):
        for name, s in (m.get(key) or {}).items():
            t2 = s.get("table2", {})
            rows.append(
                f"| {what} {name} | {count(s['n'])} | {num(t2.get('mean_iou'), 4)} | "
                f"{deg(t2.get('median_rot_deg'))} | {pct(s.get('share_rot_over_90'))} | "
                f"{pct(s.get('median_t_rel'), 2)} |"
            )
    if not rows:
        return []
    return [
        "| images | n | mean IoU | median rotation error | over 90 deg | "
        "median relative translation error |",
        "|---|---|---|---|---|---|",
        *rows,
    ]


# -- sections -----------------------------------------------------------------------------
def _satpose(*args) -> list[str]:
    return [sys.executable, "-m", "satpose", *map(str, args)]


def _bench(script: str, *args) -> list[str]:
    return [sys.executable, f"bench/{script}", *map(str, args)]


def _shown(cmd: list[str]) -> str:
    """A command as a user types it (``satpose ...``, ``python bench/...``)."""
    cmd = [str(c) for c in cmd]
    if cmd[1:3] == ["-m", "satpose"]:
        return " ".join(["satpose", *cmd[3:]])
    if cmd[0] == "bash":
        return " ".join(cmd)
    return " ".join(["python", *cmd[1:]])


@dataclass
class Section:
    name: str
    title: str
    file: str  # in docs/results/
    about: str  # what the file is and how long the commands take
    commands: Callable[[Path], list[list[str]]]  # run in order by --run (work folder)
    result: Callable[[Path], Path]  # the file the commands wrote (copied to docs/results)
    body: Callable[[dict], list[str]]  # docs/results.md's lines from the file
    readme: Callable[[dict], list[str]] | None = None  # the README block, where there is one
    before: Callable[[Path], None] = field(default=lambda work: None)
    parse: Callable[[str], dict] | None = None  # a command that prints, not writes, its result

    def run_hint(self) -> str:
        return f"{REGEN} --run --only {self.name}"

    def missing(self) -> str:
        return f"not measured yet: run `{self.run_hint()}`"


def _shipped_commands(work: Path) -> list[list[str]]:
    data = work / "test9001"
    render = _satpose("render", data, "--test", 1000, "--size", "960x600", "--seed", 9001)
    render += ["--workers", "0", "--no-progress"]
    evaluate = _satpose("evaluate", "tango-quick", data, "--split", "test")
    evaluate += ["--out", str(work / "eval-test9001"), "--overwrite"]
    return [render, evaluate]  # a finished render rerun with the same options is kept


def _shipped_body(m: dict) -> list[str]:
    out = shipped_table(scores_from_metrics(m))
    groups = group_table(m)
    if groups:
        out += ["", "The fused pose by background and by object size (the true box's larger side"]
        out += ["over the image width: small under 0.1, medium 0.1-0.2, large 0.2-0.4):", ""]
        out += groups
    counts = m.get("method_counts") or {}
    if counts:
        used = ", ".join(f"{k} {count(v)}" for k, v in counts.items())
        out += ["", f"Reported pose by method: {used}."]
    if _finite(m.get("mean_ms_per_image")) is not None:
        out += [f"Mean time per image (detector + pose): {num(m['mean_ms_per_image'], 1)} ms."]
    return out


def _shipped_readme(m: dict) -> list[str]:
    return [
        f"tango-quick on {count(m['n'])} test images rendered by `satpose render` (seed 9001,",
        "960x600), no training, its shipped settings (docs/results.md names the commands):",
        "",
        *shipped_table(scores_from_metrics(m)),
    ]


def _demo_commands(work: Path) -> list[list[str]]:
    return [_satpose("demo", work / "demo")]


def _demo_before(work: Path) -> None:
    # the demo reuses a folder it has run in: a new measurement starts from nothing
    folder = work / "demo"
    if (folder / "demo.json").is_file():
        print(f"removing the earlier demo folder {folder}", flush=True)
        shutil.rmtree(folder)


def _demo_block(m: dict) -> list[str]:
    """What ``satpose demo`` prints at its end, from its metrics.json."""
    from satpose.metrics.table2 import table2_text

    lines = [
        f"Table II on {m.get('n', '-')} synthetic test images ({DEMO_SIZE}):",
        *table2_text(m).splitlines(),
        "report: satpose-demo/run/report/report.html",
        "contact sheet of the training images: satpose-demo/contact_sheet.png",
    ]
    wall = _finite((m.get("_made_by") or {}).get("wall_s"))
    if wall is not None:
        lines.append(f"done in {wall / 60:.1f} min (this invocation)")
    return ["```text", *lines, "```"]


def _demo_body(m: dict) -> list[str]:
    out = _demo_block(m)
    extra = []
    if _finite(m.get("median_t_rel")) is not None:
        extra.append(f"median relative translation error {pct(m['median_t_rel'], 2)}")
    if _finite(m.get("share_rot_over_90")) is not None:
        extra.append(f"{pct(m['share_rot_over_90'])} of the attitudes more than 90 deg off")
    counts = m.get("method_counts") or {}
    if counts:
        extra.append("pose by method: " + ", ".join(f"{k} {count(v)}" for k, v in counts.items()))
    if extra:
        out += ["", "Also in its metrics.json: " + "; ".join(extra) + "."]
    return out


def _domains_commands(work: Path) -> list[list[str]]:
    args = ["--model", "tango-quick", "--n", 100, "--work", work / "domains"]
    return [_bench("bench_domains.py", *args)]


def _domains_body(d: dict) -> list[str]:
    out = [
        f"{d.get('model', '-')} on {d.get('n', '-')} images per domain at {d.get('size', '-')} "
        f"(seed {d.get('seed', '-')}); ratio: the SPEED score over the `speed` domain's "
        "(targets: ratio at most 2, Earth-background median IoU at least 0.85).",
        "",
        "| domain | background | images | SPEED score | ratio | median IoU | "
        "median rotation error | over 90 deg | median relative translation error |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in d.get("rows", []):
        out.append(
            f"| {r['domain']} | {r['background']} | {count(r['n'])} | "
            f"{num(r.get('speed_score'), 4)} | {num(r.get('ratio'), 2)} | "
            f"{num(r.get('median_iou'), 4)} | {deg(r.get('median_rot_deg'))} | "
            f"{pct(r.get('share_rot_over_90'))} | {pct(r.get('median_t_rel'), 2)} |"
        )
    if d.get("flags"):
        out += ["", f"The calibrated flag, {d['flags']}."]
    return out


def _onnx_commands(work: Path) -> list[list[str]]:
    args = ["--run", "tango-quick", "--threads", 2, "--render", 100, "--agree", 100]
    return [_bench("bench_onnx.py", *args, "--exporter", "torchscript")]


_ONNX_TIME = re.compile(
    r"^\s*(pytorch-eager|onnxruntime)\s+median\s+([\d.]+) ms/image\s+p90\s+([\d.]+)"
)
_ONNX_SPEEDUP = re.compile(r"speed-up ONNX Runtime vs eager: ([\d.]+)x")


def parse_onnx(stdout: str) -> dict:
    """bench_onnx.py's printed result as a dict (its lines kept as printed)."""
    lines = [ln.rstrip() for ln in stdout.splitlines() if ln.strip()]
    out: dict = {"printed": lines}
    for ln in lines:
        if m := _ONNX_TIME.match(ln):
            key = m[1].replace("-", "_")
            out[f"{key}_ms"], out[f"{key}_p90_ms"] = float(m[2]), float(m[3])
        elif m := _ONNX_SPEEDUP.search(ln):
            out["speedup"] = float(m[1])
    if "speedup" not in out:
        raise ValueError("bench_onnx.py printed no speed-up line")
    return out


def _onnx_body(d: dict) -> list[str]:
    out = []
    if d.get("printed"):
        out += ["Printed:", "", "```text", *d["printed"], "```", ""]
    if _finite(d.get("speedup")) is not None:
        out.append(
            f"Speed-up of ONNX Runtime over PyTorch eager: {num(d['speedup'], 2)}x "
            f"(ONNX Runtime {num(d.get('onnxruntime_ms'), 2)} ms an image, PyTorch eager "
            f"{num(d.get('pytorch_eager_ms'), 2)} ms; the bench's targets: at least 1.5x, "
            "at most 50 ms)."
        )
    return out


def _own_commands(work: Path) -> list[list[str]]:
    args = ["--work", work / "own-spacecraft", "--json", work / "own-spacecraft.json"]
    return [_bench("bench_own_spacecraft.py", *args)]


def _own_value(v) -> str:
    f = _finite(v) if isinstance(v, float) else None
    return f"{f:.4g}" if f is not None else str(v)


def _own_body(d: dict) -> list[str]:
    lab, pred = d.get("labels") or {}, d.get("predict") or {}
    sc = pred.get("spacecraft") or {}
    out = [
        f"A mesh satpose had never seen (`{d.get('mesh', '-')}`, trimesh primitives, 12 "
        f"keypoints given), {d.get('n_train', '-')} training and {d.get('n_test', '-')} test "
        f"images at {d.get('size', '-')} (seed {d.get('seed', '-')}), "
        f"{lab.get('labels', '-')} labels measured; `satpose train --minutes "
        f"{_own_value(d.get('train_minutes', '-'))}` (the default preset, random weights) and "
        "`satpose predict`, no mesh flag after the render.",
        "",
        "| figure | measured | target | |",
        "|---|---|---|---|",
    ]
    for r in d.get("figures", []):
        met = "met" if r.get("met") else "NOT met"
        out.append(f"| {r['figure']} | {_own_value(r.get('value'))} | {r['target']} | {met} |")
    extra = [f"lowest box IoU {num(lab.get('box_iou_min'), 4)}"]
    extra.append(f"keypoint counts in the predictions {pred.get('keypoint_counts', '-')}")
    extra.append(f"failed images {pred.get('failed', '-')}")
    if sc:
        extra.append(f"predictions' spacecraft {sc.get('name')} ({sc.get('keypoints')} keypoints)")
    out += ["", "Also: " + "; ".join(extra) + "."]
    if d.get("commands"):
        out += ["", "The commands it ran:", "", "```bash", *d["commands"], "```"]
    return out


def _tune_commands(work: Path) -> list[list[str]]:
    return [["bash", "scripts/tune_transformer_study.sh", str(work / "tune-transformer")]]


def _tune_body(d: dict) -> list[str]:
    """The samplers' best-so-far at trials 10/20/30, the budget check, the optimum's test."""
    out = [
        "Best validation SPEED score so far (lower is better) of `satpose tune transformer` "
        "studies, 200 steps a trial, the same seeds for every sampler; per seed, then the "
        "mean over seeds.",
        "",
        "| sampler | per seed @10 | @20 | @30 | mean @10 | @20 | @30 |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in (d.get("samplers") or {}).items():
        at = r.get("at", {})
        seeds = [", ".join(num(v, 4) for v in at[k]["per_seed"]) for k in ("10", "20", "30")]
        means = [num(at[k]["mean"], 4) for k in ("10", "20", "30")]
        out.append(f"| {name} | " + " | ".join(seeds + means) + " |")
    if d.get("baseline_score") is not None:
        out += ["", f"The baseline (the quick preset's values) at the same budget: "
                f"{num(d['baseline_score'], 4)}."]  # fmt: skip
    b = d.get("budget") or {}
    if b.get("spearman") is not None:
        out += [
            "",
            f"Budget check: {b['n_points']} configurations at {b['steps'][0]} and "
            f"{b['steps'][1]} steps, Spearman rank correlation {num(b['spearman'], 3)} "
            f"(p = {b['spearman_p']:.3g}).",
        ]
    opt, tests = d.get("optimum") or {}, d.get("optimum_vs_baseline") or {}
    if tests:
        out += [
            "",
            f"Retrained at {opt.get('steps')} steps and evaluated on the test images: the "
            f"stable optimum of {opt.get('study')} {opt.get('tuned', {}).get('params')} "
            f"against the baseline {opt.get('baseline', {}).get('params')}.",
            "",
            "| per image | tuned mean / median | baseline mean / median | difference of "
            "means | paired t-test p | Wilcoxon p |",
            "|---|---|---|---|---|---|",
        ]
        for c, t in tests.items():
            out.append(
                f"| {c} ({t['n']} images) | {num(t['new_mean'], 4)} / {num(t['new_median'], 4)} "
                f"| {num(t['base_mean'], 4)} / {num(t['base_median'], 4)} | "
                f"{t['mean_difference']:+.4f} | {t['p_ttest']:.3g} | {t['p_wilcoxon']:.3g} |"
            )
    return out


SECTIONS: tuple[Section, ...] = (
    Section(
        "shipped",
        "tango-quick on 1,000 test images (seed 9001)",
        "tango-quick-test9001.json",
        "The `metrics.json` of `satpose evaluate` on 1,000 test images of seed 9001 at "
        "960x600, the shipped model as it is (no training, its own settings: test-time "
        "aids on). About 3 minutes on 2 CPU cores: the render about 11 s at bench_render's "
        "90.9 images/s (960x600, 2 workers), the evaluation about 0.1 s an image (94-105 ms "
        "measured on 200 such images, one thread).",
        _shipped_commands,
        lambda work: work / "eval-test9001" / "metrics.json",
        _shipped_body,
        _shipped_readme,
    ),
    Section(
        "demo",
        "The demo (`bash scripts/demo.sh`)",
        "demo.json",
        "The `metrics.json` of the demo's evaluation (`satpose-demo/run/eval/test/"
        "metrics.json` after `bash scripts/demo.sh`): 2,000 training and 100 test images "
        f"rendered at {DEMO_SIZE}, tango-quick's detector fine-tuned for at most 15 "
        "minutes (kept only for a validation gain beyond noise), evaluated on the 100 "
        "test images. At most 20 minutes on 2 CPU cores. Below, the block it prints at "
        "its end.",
        _demo_commands,
        lambda work: work / "demo" / "run" / "eval" / "test" / "metrics.json",
        _demo_body,
        _demo_block,
        before=_demo_before,
    ),
    Section(
        "domains",
        "tango-quick across image domains",
        "domains-tango-quick.json",
        "What `bench/bench_domains.py` writes (WORK/domains-tango-quick.json): the model "
        "on five test sets of 200 images (the SPEED-like look, the randomised and the "
        "held-out appearance, the `lightbox` domain, the spacecraft over held-out "
        "backgrounds), by background. Not timed yet: five renders and five evaluations "
        "of 200 images (about 20 s each at 0.1 s an image).",
        _domains_commands,
        lambda work: work / "domains" / "domains-tango-quick.json",
        _domains_body,
    ),
    Section(
        "onnx",
        "ONNX Runtime against PyTorch",
        "onnx.json",
        "`bench/bench_onnx.py` on tango-quick: the whole pipeline at batch 1 on 1920x1200 "
        "images, PyTorch eager against ONNX Runtime, 2 threads; what it prints, kept as "
        "printed (`printed`) and parsed. About a minute (the export about half a minute).",
        _onnx_commands,
        lambda work: work / "onnx.json",
        _onnx_body,
        parse=parse_onnx,
    ),
    Section(
        "own-spacecraft",
        "Your own spacecraft: the acceptance check",
        "own-spacecraft.json",
        "What `bench/bench_own_spacecraft.py` writes: a spacecraft built from trimesh "
        "primitives (cylinder bus, two panels on struts, cone antenna; 3 x 0.8 x 1.4 m) as "
        "GLB with 12 keypoints, rendered by `satpose render --mesh --keypoints`; the labels' "
        "keypoints against the given keypoints projected, the mask's box against the "
        "projected mesh's, then a one-minute `satpose train` and `satpose predict` with no "
        "mesh flag. About a minute on 2 CPU cores (the train is capped at 1 minute).",
        _own_commands,
        lambda work: work / "own-spacecraft.json",
        _own_body,
    ),
    Section(
        "tune-transformer",
        "GP-UCB against random search and TPE on the transformer study",
        "tune-transformer.json",
        "What `bench/bench_tune_study.py` writes at the end of "
        "`bash scripts/tune_transformer_study.sh` (comparison.json): 8,000 160-px crops "
        "and 500 test images rendered, GP-UCB, random search and TPE each with seeds 0 "
        "and 1 (30 trials each, 42 to 64 s a trial on average per study, on one core), "
        "the budget check, and GP-UCB's stable optimum and the baseline retrained at 1,500 "
        "steps and tested. Under 2 hours on 2 CPU cores (measured: 2 minutes of rendering, "
        "then 104 from the first trial to the comparison, one study "
        "per core).",
        _tune_commands,
        lambda work: work / "tune-transformer" / "compare" / "comparison.json",
        _tune_body,
    ),
)
BY_NAME = {s.name: s for s in SECTIONS}


def _card_section(card_path: Path) -> list[str]:
    out = ["## tango-quick as recorded in its model card", ""]
    try:
        card = json.loads(card_path.read_text())
        scores = scores_from_card(card)
    except (OSError, ValueError, KeyError) as e:
        return [*out, f"No model card readable at `{_rel(card_path)}` ({type(e).__name__})."]
    out += [
        f"As recorded in the model card (`{_rel(card_path)}`, its `metrics`), not re-measured by "
        "this page's commands; evaluated on: "
        f"{scores['where'] or 'not stated'}.",
        "",
        *shipped_table(scores),
    ]
    return out


def _card_readme(card_path: Path, hint: str) -> list[str]:
    scores = scores_from_card(json.loads(card_path.read_text()))
    text = (
        f"As recorded in tango-quick's model card (no training), evaluated on: "
        f"{scores['where']}. A fresh run of that evaluation for docs/results.md: "
        f"not measured yet: run `{hint}`."
    )
    return [*textwrap.wrap(text, 88, break_on_hyphens=False), "", *shipped_table(scores)]


def _rel(p: Path) -> str:
    """``p`` relative to the repository where it lies in it (no machine paths in docs)."""
    try:
        return str(Path(p).resolve().relative_to(ROOT))
    except ValueError:
        return Path(p).name


# -- writing ------------------------------------------------------------------------------
def load(results: Path, section: Section) -> dict | None:
    path = results / section.file
    if not path.is_file():
        return None
    return json.loads(path.read_text())


def render_page(results: Path, card: Path) -> tuple[str, dict[str, list[str]]]:
    """docs/results.md's text and the README blocks, from the files in ``results``."""
    page = [
        "# Results",
        "",
        "<!-- Written by `python bench/results.py` from docs/results/*.json: edit those",
        "     (by rerunning their commands), not this page. -->",
        "",
        f"Every table here is written by `{REGEN}` from the JSON files in",
        "docs/results/, each written by the command its section names; the README's",
        f"numbers are copied from this page by the same script. `{REGEN} --run` first",
        "reruns every command (at least 25 minutes on 2 CPU cores, up to 20 of them the",
        "demo's), then writes this page and the README. A section whose file is missing",
        "says so; no number here is typed by hand.",
        "All numbers are on images rendered by `satpose render` (satpose's Tango-like",
        "model, not SPEED's images), on CPU.",
        "",
    ]
    blocks: dict[str, list[str]] = {}
    for s in SECTIONS:
        data = load(results, s)
        page += [f"## {s.title}", "", s.about, ""]
        page += [f"File: `docs/results/{s.file}`, written by `{s.run_hint()}`, which runs:", ""]
        page += ["```bash", *(_shown(c) for c in s.commands(WORK)), "```", ""]
        if data is None:
            page += [s.missing() + ".", ""]
            block = [s.missing() + "."]
        else:
            made = data.get("_made_by") or {}
            if made:
                page += [
                    f"This file: {made.get('date', '-')}, {num(made.get('wall_s', 0) / 60, 1)} "
                    f"min of wall time on {made.get('cpus', '-')} CPU cores.",
                    "",
                ]
            page += [*s.body(data), ""]
            block = s.readme(data) if s.readme else []
        if s.readme:
            blocks[s.name] = block
        if s.name == "shipped":
            page += [*_card_section(card), ""]
            if data is None:
                with contextlib.suppress(OSError, ValueError, KeyError):
                    blocks[s.name] = _card_readme(card, s.run_hint())
    return "\n".join(page).rstrip() + "\n", blocks


def fill_readme(text: str, blocks: dict[str, list[str]]) -> str:
    """``text`` with each ``<!-- results:NAME -->`` ... ``<!-- /results:NAME -->``
    block replaced by ``blocks[NAME]``; a marker pair missing is a ValueError."""
    for name, lines in blocks.items():
        start, end = f"<!-- results:{name} -->", f"<!-- /results:{name} -->"
        pattern = re.compile(re.escape(start) + r".*?" + re.escape(end), re.S)
        if not pattern.search(text):
            raise ValueError(f"README has no {start} ... {end} block")
        body = "\n".join([start, *lines, end])
        text = pattern.sub(lambda _m, body=body: body, text, count=1)
    return text


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _without_paths(data, work: Path):
    """``data`` with the work folder's absolute path cut to its name in every string
    (a result file names no folder of the machine that made it)."""
    if isinstance(data, dict):
        return {k: _without_paths(v, work) for k, v in data.items()}
    if isinstance(data, list):
        return [_without_paths(v, work) for v in data]
    if isinstance(data, str):
        for prefix in {str(work.resolve()), str(work)}:
            data = data.replace(prefix, work.name)
    return data


def run_section(s: Section, work: Path, results: Path) -> None:
    """Run a section's commands in ``work`` and copy their result into ``results``."""
    # the commands run in the repository, their paths relative to it
    (ROOT / work).mkdir(parents=True, exist_ok=True)
    s.before(ROOT / work)
    t0 = time.monotonic()
    shown, printed = [], ""
    for cmd in s.commands(work):
        shown.append(_shown(cmd))
        print(f"+ {shown[-1]}", flush=True)
        if s.parse:
            proc = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True, cwd=ROOT)
            sys.stdout.write(proc.stdout)
            printed += proc.stdout
        else:
            subprocess.run(cmd, check=True, cwd=ROOT)
    data = s.parse(printed) if s.parse else json.loads((ROOT / s.result(work)).read_text())
    data = _without_paths(data, ROOT / work)
    data["_made_by"] = {
        "commands": [_without_paths(c, ROOT / work) for c in shown],
        "wall_s": round(time.monotonic() - t0, 1),
        "cpus": os.cpu_count(),
        "date": time.strftime("%Y-%m-%d"),
    }
    _write(results / s.file, json.dumps(data, indent=2) + "\n")
    print(f"{s.name}: wrote {results / s.file} ({data['_made_by']['wall_s'] / 60:.1f} min)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="store_true", help="rerun the commands first")
    ap.add_argument("--only", nargs="+", choices=list(BY_NAME), help="sections to --run")
    ap.add_argument("--check", action="store_true", help="exit 1 if a written file is stale")
    ap.add_argument("--list", action="store_true", help="print the sections and commands")
    ap.add_argument("--results", type=Path, default=RESULTS, help="folder of the JSON files")
    ap.add_argument("--page", type=Path, default=PAGE, help="the page to write")
    ap.add_argument("--readme", type=Path, default=README, help="README with marker blocks")
    ap.add_argument("--no-readme", action="store_true", help="leave the README alone")
    ap.add_argument("--card", type=Path, default=CARD, help="tango-quick's model card")
    ap.add_argument("--work", type=Path, default=WORK, help="--run's folder, in the repository")
    a = ap.parse_args(argv)
    try:
        import satpose  # noqa: F401
    except ImportError:
        print(
            "error: satpose is not importable: activate its environment first "
            "(source .venv/bin/activate), or run .venv/bin/python bench/results.py",
            file=sys.stderr,
        )
        return 2
    if a.list:
        for s in SECTIONS:
            print(f"{s.name}: docs/results/{s.file}")
            for c in s.commands(a.work):
                print(f"  {_shown(c)}")
        return 0
    if a.run:
        for s in [BY_NAME[n] for n in a.only] if a.only else SECTIONS:
            run_section(s, a.work, a.results)
    page, blocks = render_page(a.results, a.card)
    targets = [(a.page, page)]
    if not a.no_readme:
        targets.append((a.readme, fill_readme(a.readme.read_text(), blocks)))
    if a.check:
        stale = [str(p) for p, text in targets if not p.is_file() or p.read_text() != text]
        if stale:
            print(f"stale: {', '.join(stale)} (run {REGEN})", file=sys.stderr)
            return 1
        return 0
    for path, text in targets:
        if not path.is_file() or path.read_text() != text:
            _write(path, text)
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
