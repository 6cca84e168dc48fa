"""The samplers compared on one study's objective, and the tuned optimum against the baseline.

Reads the study folders under --studies, named SAMPLER-sSEED (``satpose tune ... --out
STUDIES/gp-ucb-s0``), prints each one's best validation score so far at trials 10, 20
and 30 and the mean over seeds per sampler, and writes comparison.json and
comparison.png (best so far against trial number; the baseline configuration's score
at the same budget as a line) into --out. With --budget (bench_tune_budget.py's
budget.json) it adds the budget check's rank correlation; with --optimum (the folder of
bench_tune_optimum.py) the paired test of the retrained optimum's and baseline's
per-image errors on the same test images.

    python bench/bench_tune_study.py --studies runs/tune-study --out runs/tune-compare \\
        --budget runs/tune-budget/budget.json --optimum runs/tune-optimum
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--studies", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--budget", type=Path, help="bench_tune_budget.py's budget.json")
    ap.add_argument("--optimum", type=Path, help="bench_tune_optimum.py's --out folder")
    args = ap.parse_args()

    from satpose.metrics import read_per_image_csv
    from satpose.tune.compare import (
        CHECKPOINTS,
        budget_check,
        compare_studies,
        paired_comparison,
        plot_comparison,
    )

    found: dict[str, list[Path]] = {}
    for d in sorted(args.studies.iterdir()):
        m = re.fullmatch(r"(.+)-s(\d+)", d.name)
        if m and (d / "trials.csv").is_file():
            found.setdefault(m.group(1), []).append(d)
    if not found:
        raise SystemExit(f"{args.studies}: no SAMPLER-sSEED study folders with trials.csv")
    result = compare_studies(found)
    baseline, budget = None, None
    if args.budget is not None:
        budget = budget_check(json.loads(args.budget.read_text()))
        baseline = budget["baseline_score"]
    head = " ".join(f"{'@' + str(n):>8}" for n in CHECKPOINTS)
    print(f"{'sampler':10} {'study':14} {'trials':>6} {head}")
    for name, r in result.items():
        for study, curve in zip(r["studies"], r["curves"], strict=True):
            cells = " ".join(
                f"{curve[n - 1]:8.4f}" if len(curve) >= n else " " * 8 for n in CHECKPOINTS
            )
            print(f"{name:10} {study:14} {len(curve):6d} {cells}")
        means = " ".join(
            f"{r['at'][str(n)]['mean']:8.4f}" if r["at"][str(n)]["mean"] is not None else " " * 8
            for n in CHECKPOINTS
        )
        print(f"{name:10} {'mean':14} {'':6} {means}")
    if baseline is not None:
        print(f"baseline configuration at the same budget: {baseline:.4f}")
    if budget is not None and budget["spearman"] is not None:
        print(
            f"budget check: {budget['n_points']} points at {budget['steps']} steps, Spearman "
            f"{budget['spearman']:.3f} (p = {budget['spearman_p']:.3g})"
        )
    out = {"samplers": result, "baseline_score": baseline, "budget": budget}
    if args.optimum is not None:
        opt = json.loads((args.optimum / "optimum.json").read_text())
        new = read_per_image_csv(args.optimum / "tuned-eval" / "per_image.csv")
        base = read_per_image_csv(args.optimum / "baseline-eval" / "per_image.csv")
        out["optimum"] = {k: opt[k] for k in ("steps", "study", "baseline", "tuned")}
        out["optimum_vs_baseline"] = {
            c: paired_comparison(new, base, c) for c in ("score_speed", "e_rot_deg", "e_t_rel")
        }
        for c, p in out["optimum_vs_baseline"].items():
            print(
                f"{c}: tuned mean {p['new_mean']:.4f} / median {p['new_median']:.4f}, baseline "
                f"{p['base_mean']:.4f} / {p['base_median']:.4f}; tuned - baseline mean "
                f"{p['mean_difference']:+.4f}, median {p['median_difference']:+.4f} over {p['n']} "
                f"images; paired t-test p = {p['p_ttest']:.3g}, Wilcoxon p = {p['p_wilcoxon']:.3g}"
            )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "comparison.json").write_text(json.dumps(out, indent=1) + "\n")
    plot_comparison(result, args.out / "comparison.png", baseline)
    print(f"wrote {args.out / 'comparison.json'} and comparison.png")


if __name__ == "__main__":
    main()
