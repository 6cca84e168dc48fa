"""A study's tuned optimum against its baseline, both retrained at a longer budget.

Trains the study's ``baseline`` (its tune config's) and its GP stable optimum (the best
observed trial where it has none) with the study's own objective at --steps, ships each
pose network with the detector of --detector (a shipped model or run) and evaluates
both on the test split of --test with ``satpose evaluate``; bench_tune_study.py then
gives the paired test of the two evaluations. Resumes: a finished stage is skipped.

    python bench/bench_tune_optimum.py --study runs/tune-study/gp-ucb-s0 --data CROPS \\
        --test TEST --out runs/tune-optimum --steps 1500
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--study", type=Path, required=True, help="a satpose tune folder")
    ap.add_argument("--data", type=Path, required=True, help="the study's crop folder")
    ap.add_argument("--test", type=Path, required=True, help="a dataset with a test split")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--detector", default="tango-quick")
    args = ap.parse_args()

    from satpose.tune import load_tune_config
    from satpose.tune.objective import train_score_fn, with_steps
    from satpose.zoo import resolve_run

    cfg = load_tune_config(args.study / "tune_config.yaml")
    res = json.loads((args.study / "results.json").read_text())
    tuned = (res.get("stable_optimum") or res["best_observed"])["params"]
    tuned = {k: tuned[k] for k in cfg.space}  # the stable optimum also has its prediction
    if cfg.baseline is None:
        raise SystemExit(f"{args.study / 'tune_config.yaml'}: no baseline to compare with")
    score = train_score_fn(with_steps(cfg.objective, args.steps), cfg.space, args.data)
    detector = resolve_run(args.detector)
    sp = [sys.executable, "-m", "satpose"]
    out = {"steps": args.steps, "study": args.study.name}
    for name, params in (("baseline", cfg.baseline), ("tuned", tuned)):
        run, model, ev = (args.out / f"{name}-{k}" for k in ("run", "model", "eval"))
        val = score(params, run)
        if not (model / "pose.safetensors").is_file():
            cmd = [*sp, "ship", str(run), f"tune-{name}", "--detector-from", str(detector)]
            subprocess.run([*cmd, "--dest", str(model)], check=True)
        if not (ev / "metrics.json").is_file():
            cmd = [*sp, "evaluate", str(model), str(args.test), "--split", "test"]
            subprocess.run([*cmd, "--out", str(ev), "--overwrite"], check=True)
        m = json.loads((ev / "metrics.json").read_text())
        out[name] = {"params": params, "val_score": val, "test": m.get("table2", m)}
        print(f"{name} {params}: validation {val:.4f} at {args.steps} steps; test {ev}", flush=True)
    (args.out / "optimum.json").write_text(json.dumps(out, indent=1, default=str) + "\n")


if __name__ == "__main__":
    main()
