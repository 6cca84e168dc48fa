"""Benchmark the tuning samplers: simple regret against evaluations on Branin and Hartmann-6.

Every method starts from the same 10 uniformly drawn points per seed (enqueued), then
proposes the rest itself. Prints median and quartiles of the simple regret (best value
so far minus the known minimum) at a few budgets and at the end, and the seconds each
proposal took. Each (function, method, seed) run is saved as JSON under --out, so an
interrupted benchmark resumes where it stopped.

    OMP_NUM_THREADS=1 python bench/bench_tune.py                 # the full benchmark
    python bench/bench_tune.py --seeds 2 --evals 20 --functions branin   # a quick look
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

BUDGETS = {"branin": 50, "hartmann6": 100}
METHODS = ("gp-ucb", "gp-ei", "tpe", "random")
N_INITIAL = 10


def initial_points(bounds: list[tuple[float, float]], seed: int) -> list[dict[str, float]]:
    """The shared starting design of one seed: uniform in the box."""
    rng = np.random.default_rng(10_000 + seed)
    lo, hi = np.array(bounds).T
    pts = lo + (hi - lo) * rng.random((N_INITIAL, len(bounds)))
    return [{f"x{i}": float(v) for i, v in enumerate(p)} for p in pts]


def run_one(fn: str, method: str, seed: int, evals: int, beta: float) -> dict:
    import optuna

    from satpose.tune import synthetic
    from satpose.tune.sampler import make_sampler

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    bounds = synthetic.bounds(fn)
    opts = {"beta": beta} if method == "gp-ucb" else {}
    study = optuna.create_study(sampler=make_sampler(method, seed=seed, **opts))
    for p in initial_points(bounds, seed):
        study.enqueue_trial(p)
    values, seconds = [], []
    for _ in range(evals):
        t0 = time.perf_counter()
        trial = study.ask()
        params = {
            f"x{i}": trial.suggest_float(f"x{i}", lo, hi) for i, (lo, hi) in enumerate(bounds)
        }
        seconds.append(time.perf_counter() - t0)
        value = synthetic.evaluate(fn, params)
        study.tell(trial, value)
        values.append(value)
    best = np.minimum.accumulate(values)
    return {
        "function": fn,
        "method": method,
        "seed": seed,
        "values": values,
        "regret": (best - synthetic.optimal_value(fn)).tolist(),
        "seconds_per_suggestion": float(np.mean(seconds[N_INITIAL:])),
    }


def time_suggestions(fn: str, n_observed: int, repeats: int) -> dict[str, float]:
    """Median seconds of one proposal per method with the same ``n_observed`` finished
    trials, methods interleaved so that they share the machine's load."""
    import optuna

    from satpose.tune import synthetic
    from satpose.tune.sampler import make_sampler

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    bounds = synthetic.bounds(fn)
    dists = {f"x{i}": optuna.distributions.FloatDistribution(*b) for i, b in enumerate(bounds)}
    rng = np.random.default_rng(0)
    history = []
    for _ in range(n_observed):
        p = {k: float(d.low + (d.high - d.low) * rng.random()) for k, d in dists.items()}
        history.append(
            optuna.create_trial(params=p, distributions=dists, value=synthetic.evaluate(fn, p))
        )
    times: dict[str, list[float]] = {m: [] for m in METHODS}
    for r in range(repeats):
        for method in METHODS:
            study = optuna.create_study(sampler=make_sampler(method, seed=r))
            study.add_trials(history)
            t0 = time.perf_counter()
            trial = study.ask()
            for k, d in dists.items():
                trial.suggest_float(k, d.low, d.high)
            times[method].append(time.perf_counter() - t0)
    return {m: float(np.median(v)) for m, v in times.items()}


def _write_json(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(obj, f)
    os.replace(tmp, path)


def summarise(runs: list[dict], fn: str, evals: int) -> dict:
    checkpoints = sorted({c for c in (10, 20, 30, 50, 75, 100, evals) if c <= evals})
    out = {}
    for method in METHODS:
        rs = [r for r in runs if r["method"] == method]
        if not rs:
            continue
        reg = np.array([r["regret"][:evals] for r in rs])
        q = {c: np.percentile(reg[:, c - 1], [25, 50, 75]).tolist() for c in checkpoints}
        out[method] = {
            "n_seeds": len(rs),
            "regret_quartiles": q,
            "seconds_per_suggestion": float(np.median([r["seconds_per_suggestion"] for r in rs])),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--functions", default="branin,hartmann6")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--seeds", type=int, default=10, help="how many seeds to run")
    ap.add_argument("--first-seed", type=int, default=0, help="run seeds from this one")
    ap.add_argument(
        "--evals", type=int, default=None, help="override 50 (Branin) / 100 (Hartmann-6)"
    )
    ap.add_argument("--beta", type=float, default=None, help="gp-ucb beta (default: the sampler's)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_tune"))
    ap.add_argument(
        "--timing",
        type=int,
        metavar="N",
        help="only time proposals after N finished trials, methods interleaved",
    )
    args = ap.parse_args()

    import torch

    from satpose.tune.sampler import DEFAULT_BETA

    torch.set_num_threads(1)
    beta = DEFAULT_BETA if args.beta is None else args.beta
    if args.timing:
        for fn in args.functions.split(","):
            t = time_suggestions(fn, args.timing, repeats=5)
            print(f"{fn}, {args.timing} finished trials: seconds per proposal (median of 5)")
            print("  " + "  ".join(f"{m} {v:.3f}" for m, v in t.items()))
        return
    summary = {"beta": beta, "functions": {}}
    for fn in args.functions.split(","):
        evals = args.evals or BUDGETS[fn]
        folder = args.out / f"{fn}-e{evals}"
        methods = args.methods.split(",")

        def path(method: str, seed: int, folder: Path = folder) -> Path:
            tag = f"beta{beta:g}" if method == "gp-ucb" else ""
            return folder / f"{method}{tag}-seed{seed}.json"

        # Seed-major, so an interrupted benchmark has the same seeds for every method.
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            for method in methods:
                if path(method, seed).exists():
                    continue
                r = run_one(fn, method, seed, evals, beta)
                _write_json(path(method, seed), r)
                print(f"{fn} {method} seed {seed}: regret {r['regret'][-1]:.3g}", flush=True)
        # Summarise every seed on disk that all methods have (also other processes' runs).
        seeds = [k for k in range(1000) if all(path(m, k).exists() for m in methods)]
        runs = [json.loads(path(m, k).read_text()) for m in methods for k in seeds]
        s = summarise(runs, fn, evals)
        summary["functions"][fn] = {"evals": evals, "seeds": seeds, "methods": s}
        print(f"\n{fn}, {evals} evaluations, {len(seeds)} seeds: simple regret median [q25, q75]")
        print(f"{'method':8s} {'at 20':>24s} {'final':>28s} {'s/suggestion':>13s}")
        for method, m in s.items():
            q20 = m["regret_quartiles"][min(20, evals)]
            qe = m["regret_quartiles"][evals]
            print(
                f"{method:8s} {q20[1]:9.3g} [{q20[0]:.2g}, {q20[2]:.2g}]"
                f" {qe[1]:11.3g} [{qe[0]:.2g}, {qe[2]:.2g}] {m['seconds_per_suggestion']:12.3f}"
            )
        if "gp-ucb" in s:
            ucb = s["gp-ucb"]["regret_quartiles"][evals][1]
            for other, factor in (("tpe", 1.0), ("random", 5.0)):
                if other in s:
                    ref = s[other]["regret_quartiles"][evals][1]
                    ok = ucb * factor < ref
                    print(
                        f"target gp-ucb x{factor:g} < {other}: {ucb * factor:.3g} vs {ref:.3g} "
                        f"{'met' if ok else 'NOT met'}"
                    )
    _write_json(args.out / f"summary-{args.functions.replace(',', '-')}.json", summary)


if __name__ == "__main__":
    main()
