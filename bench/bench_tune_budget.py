"""Does a tune study's short per-trial budget rank configurations as a longer one does?

Trains a handful of configurations of a tune config's space (its ``baseline`` first,
then points spread over the transformer study's space) at the config's own number of steps
and at ``--factor`` times that, with the study's own objective (the same training and
score), and prints each score and Spearman's rank correlation between the two budgets.
Each run is a run folder under --out (resumed when the script is rerun); the scores
are saved in --out/budget.json.

    python bench/bench_tune_budget.py --data CROPS --out runs/tune-budget
    python bench/bench_tune_budget.py --data CROPS --out runs/tune-budget --points 3 --factor 2
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

#: Points spread over the transformer study's space (learning rate over its decades).
SPREAD = [
    {"lr": 1e-4, "dropout": 0.2, "encoder": 2, "decoder": 1},
    {"lr": 5e-3, "dropout": 0.1, "encoder": 1, "decoder": 3},
    {"lr": 3e-5, "dropout": 0.4, "encoder": 4, "decoder": 2},
    {"lr": 3e-3, "dropout": 0.3, "encoder": 3, "decoder": 4},
    {"lr": 5e-4, "dropout": 0.05, "encoder": 2, "decoder": 2},
]


def score_at(cfg, params: dict[str, Any], steps: int, data: Path, run_dir: Path) -> float:
    """The study's score of ``params`` with the schedule set to ``steps``."""
    from satpose.tune.objective import train_score_fn, with_steps

    return train_score_fn(with_steps(cfg.objective, steps), cfg.space, data)(params, run_dir)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="transformer", help="a packaged name or a YAML")
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--points", type=int, default=len(SPREAD) + 1)
    ap.add_argument("--factor", type=int, default=4)
    args = ap.parse_args()

    from satpose.tune import load_tune_config
    from satpose.tune.compare import budget_check
    from satpose.tune.config import PACKAGED

    cfg = load_tune_config(PACKAGED.get(args.config, Path(args.config)))
    short = int(cfg.objective.overrides["optim.steps"])
    budgets = (short, short * args.factor)
    points = ([cfg.baseline] if cfg.baseline else []) + SPREAD
    points = points[: args.points]
    args.out.mkdir(parents=True, exist_ok=True)
    saved = args.out / "budget.json"
    rows = json.loads(saved.read_text()) if saved.is_file() else []
    done = {(json.dumps(r["params"], sort_keys=True), r["steps"]) for r in rows}
    for i, params in enumerate(points):
        for steps in budgets:
            if (json.dumps(params, sort_keys=True), steps) in done:
                continue
            s = score_at(cfg, params, steps, args.data, args.out / f"p{i}-{steps}")
            rows.append({"point": i, "params": params, "steps": steps, "score": s})
            saved.write_text(json.dumps(rows, indent=1))
            print(f"point {i} {params} at {steps} steps: score {s:.4f}", flush=True)
    by = {(r["point"], r["steps"]): r["score"] for r in rows}
    check = budget_check(rows)
    print(f"{'point':>5} " + " ".join(f"{b:>7} steps" for b in budgets))
    for p in sorted({p for p, _ in by if all((p, b) in by for b in budgets)}):
        print(f"{p:>5} " + " ".join(f"{by[(p, b)]:13.4f}" for b in budgets))
    if check["spearman"] is not None:
        rho, pval, n = check["spearman"], check["spearman_p"], check["n_points"]
        print(f"Spearman rank correlation over {n} points: {rho:.3f} (p = {pval:.3f})")


if __name__ == "__main__":
    main()
