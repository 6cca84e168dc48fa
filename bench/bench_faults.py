"""The fault table: ``satpose render``, ``train`` and ``tune`` killed with SIGKILL at
random moments (seeded), resumed by running the same command again, and compared with
an uninterrupted run; then bad inputs of each kind, with the exit code and the message
each gets.

    .venv/bin/python bench/bench_faults.py [--kills 10] [--seed 0] [--stages render,train,tune]

Each stage runs the same command until at least ``--kills`` kills have landed on a
running process: a run is killed after a random time drawn uniformly from 0.25 to 1.0
times a fresh run's wall time (1.1 times for a resumed run, which may then finish),
and the next one resumes it; a run that finishes first ends an episode, whose outputs
are then compared with the uninterrupted run's. Sizes, chosen to run in a few minutes on 2 cores:

- render: 160 train + 40 test images at 160x100 (SPEED layout, one worker); every file
  is compared byte for byte (images, masks, label files, camera.json, render state).
- train: the quick preset with tiny networks (tinynet_e backbones, 48x48 crops) on a
  SPEED+-layout example set of 16 + 4 images at 128x80, batches of 2, 3 epochs (24
  steps), a checkpoint after every step; the weights (best ones and the last
  checkpoint's networks and optimiser) are compared bit for bit, history.csv row by
  row (less its wall-time column), config.yaml, dataset.json, train_histogram.json.
- tune: 10 trials of a Python objective (a quadratic, 0.4 s each) with the random
  sampler on the default SQLite storage (heartbeat 1 s, grace period 2 s); compared:
  the number of finished trials, each trial's score against the objective at its
  parameters, no logical trial finished twice, none lost (a killed trial is re-run
  with its parameters), and the trials before the first kill against the
  uninterrupted run's (after a resume a worker draws its own seed, by design).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_faults_inputs import bad_input_rows  # noqa: E402

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
TINY_TRAIN = """\
model:
  pose: {backbone: tinynet_e, input_size: [48, 48], d_model: 16, nhead: 2,
         num_encoder_layers: 1, num_decoder_layers: 1, dim_feedforward: 32,
         head_hidden: 32, num_queries: 2}
  detector: {backbone: tinynet_e, input_size: [48, 80], channels: 16}
data: {batch_size: 2, workers: 0, augment: {photometric_p: 0.0}}
optim: {epochs: 3}
runtime: {device: cpu, minutes: null, checkpoint_every: 1}
"""
TUNE = {
    "space": {"a": {"low": 0.0, "high": 1.0}, "b": {"low": 0.0, "high": 1.0}},
    "objective": {
        "kind": "python",
        "target": "satpose.tune.synthetic:quadratic",
        "kwargs": {"sleep_s": 0.4},
    },
    "sampler": {"name": "random", "seed": 0},
    "study": {"trials": 10, "heartbeat_interval": 1, "grace_period": 2, "poll_seconds": 0.5},
}


def satpose(*args: str | Path) -> list[str]:
    return [sys.executable, "-m", "satpose", *map(str, args)]


def run(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=REPO, env=ENV, capture_output=True, text=True, timeout=900)


def run_with_kills(cmd: list[str], rng: np.random.Generator, t_est: float) -> tuple[int, float]:
    """Run ``cmd`` again and again, killing each run (SIGKILL) after a random time, until
    one finishes. The first run is killed within ``t_est`` (the last fresh run's wall
    time), a resumed one within 1.1 times it. Returns how many kills landed on a
    running process and the new estimate (the first run's time when it finished)."""
    kills = 0
    for _ in range(200):
        hi = 1.1 if kills else 1.0
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            cmd, cwd=REPO, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        try:
            _, err = proc.communicate(timeout=float(rng.uniform(0.25, hi)) * t_est)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.communicate()
            kills += 1
            continue
        if proc.returncode != 0 and b"this run has finished" not in err:  # killed at its end
            raise RuntimeError(f"{' '.join(cmd)}: exit {proc.returncode}: {err.decode()[-800:]}")
        return kills, (time.perf_counter() - t0 if kills == 0 else t_est)
    raise RuntimeError(f"{' '.join(cmd)}: never finished between kills")


# -- comparisons: (lost, duplicated or left over, different) ---------------------------
def _files(root: Path) -> dict[str, bytes]:
    from satpose.locks import LOCK_DIR

    found = (p for p in root.rglob("*") if p.is_file() and LOCK_DIR not in p.parts)
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in found}


def compare_render(ref: Path, got: Path) -> tuple[list, list, list]:
    a, b = _files(ref), _files(got)
    lost = [k for k in a if k not in b]
    extra = [k for k in b if k not in a]
    differs = [k for k in a if k in b and a[k] != b[k]]
    for name in ("train.json", "test.json"):
        names = [d["filename"] for d in json.loads(b.get(name, b"[]"))]
        extra += [f"{name}: {n}" for n in set(names) if names.count(n) > 1]
    return lost, extra, differs


def _tensors_equal(a, b) -> bool:  # noqa: ANN001
    import torch

    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_tensors_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_tensors_equal(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def _same_weights(a: Path, b: Path) -> bool:
    """Every tensor bit for bit and the same metadata (the files' bytes differ between
    any two runs: safetensors writes its metadata in hash order)."""
    from safetensors import safe_open

    with safe_open(str(a), "pt") as fa, safe_open(str(b), "pt") as fb:
        names = list(fa.keys())
        if fa.metadata() != fb.metadata() or set(names) != set(fb.keys()):
            return False
        return all(_tensors_equal(fa.get_tensor(k), fb.get_tensor(k)) for k in names)


def _history(path: Path) -> list[tuple]:
    rows = list(csv.DictReader(path.open()))
    return [tuple(v for k, v in r.items() if k != "time_s") for r in rows]


def compare_train(ref: Path, got: Path) -> tuple[list, list, list]:
    from satpose.training import checkpoint as ckpt

    weights = ("pose.safetensors", "detector.safetensors")
    names = ("config.yaml", "dataset.json", "train_histogram.json")
    lost = [n for n in (*weights, *names) if not (got / n).is_file()]
    differs = [
        n for n in names if n not in lost and (ref / n).read_bytes() != (got / n).read_bytes()
    ]
    differs += [n for n in weights if n not in lost and not _same_weights(ref / n, got / n)]
    a, b = (ckpt.load_state(d / "checkpoints/last.ckpt") for d in (ref, got))
    parts = ("pose", "detector", "optimizer", "scheduler")
    differs += [f"last.ckpt {k}" for k in parts if not _tensors_equal(a[k], b[k])]
    ha, hb = _history(ref / "history.csv"), _history(got / "history.csv")
    want, epochs = {r[0]: r for r in ha}, [r[0] for r in hb]  # one row per validation
    lost += [f"history row of epoch {e}" for e in want if e not in epochs]
    extra = [f"history row of epoch {e}" for e in sorted(set(epochs)) if epochs.count(e) > 1]
    extra += [f"history row of epoch {e}" for e in sorted(set(epochs)) if e not in want]
    differs += [f"history row of epoch {r[0]}" for r in hb if r[0] in want and r != want[r[0]]]
    return lost, extra, differs


def _trials(folder: Path) -> list:
    import optuna

    from satpose.tune.config import StudyConfig
    from satpose.tune.study import default_storage_url, open_storage

    storage = open_storage(default_storage_url(folder), StudyConfig())
    return optuna.load_study(study_name="faults", storage=storage).get_trials()


def compare_tune(ref: Path, got: Path) -> tuple[list, list, list]:
    """Trials of a killed-and-resumed study against the budget, the objective and the
    uninterrupted study (the trials the first worker sampled, with the same seed)."""
    from optuna.trial import TrialState

    from satpose.tune.synthetic import quadratic

    n = TUNE["study"]["trials"]
    trials = _trials(got)
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    open_ = [t for t in trials if t.state in (TrialState.RUNNING, TrialState.WAITING)]
    differs = [
        f"trial {t.number} score" for t in done if t.user_attrs["score"] != quadratic(t.params)
    ]
    chains = [t.system_attrs.get("failed_trial", t.number) for t in done]
    extra = [f"trial {c} finished twice" for c in set(chains) if chains.count(c) > 1]
    extra += [f"{len(done) - n} trials over the budget"] * (len(done) > n)
    lost = [f"{n - len(done)} trials short"] * (len(done) < n)
    lost += [f"trial {t.number} left {t.state.name}" for t in open_]
    params = [t.params for t in done]
    lost += [
        f"killed trial {t.number} not re-run"
        for t in trials
        if t.state == TrialState.FAIL and len(t.params) == 2 and t.params not in params
    ]
    first = trials[0].user_attrs.get("worker") if trials else None
    same_seed = [t for t in done if t.user_attrs.get("worker") == first and len(t.params) == 2]
    expected = {t.number: t.params for t in _trials(ref)}
    differs += [f"trial {t.number} params" for t in same_seed if t.params != expected.get(t.number)]
    return lost, extra, differs


# -- stages ------------------------------------------------------------------------------
def stage(
    name: str,
    base: Path,
    command: Callable[[Path], list[str]],
    compare: Callable[[Path, Path], tuple[list, list, list]],
    kills: int,
    rng: np.random.Generator,
) -> dict:
    """Reference run, then episodes of killed-and-resumed runs until ``kills`` landed."""
    ref = base / f"{name}-ref"
    t0 = time.perf_counter()
    done = run(command(ref))
    if done.returncode != 0:
        raise RuntimeError(f"{name}: reference run failed: {done.stderr[-800:]}")
    t_ref = time.perf_counter() - t0
    row: dict = {"stage": name, "injected": 0, "survived": 0, "episodes": 0}
    row |= {"lost": [], "extra": [], "differs": []}
    t1, t_est = time.perf_counter(), t_ref
    while row["injected"] < kills:
        folder = base / f"{name}-{row['episodes']}"
        if row["episodes"] > 5 * kills:
            raise RuntimeError(f"{name}: {row['injected']} kills in {row['episodes']} episodes")
        n, t_est = run_with_kills(command(folder), rng, t_est)
        lost, extra, differs = compare(ref, folder)
        row["injected"] += n
        row["survived"] += n if not (lost or extra or differs) else 0
        row["episodes"] += 1
        for key, found in (("lost", lost), ("extra", extra), ("differs", differs)):
            row[key] += [f"episode {row['episodes']}: {f}" for f in found]
    row["t_ref"], row["t_faults"] = t_ref, time.perf_counter() - t1
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=10, help="kills per stage, at least")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stages", default="render,train,tune")
    ap.add_argument("--no-inputs", action="store_true", help="skip the bad-input table")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    import yaml

    from satpose.data.example import write_example_dataset

    with tempfile.TemporaryDirectory(prefix="satpose-faults-") as tmp:
        base = Path(tmp)
        data = write_example_dataset(
            base / "ds", layout="speedplus", n_train=16, n_test=4, size=(128, 80)
        )
        (base / "tiny.yaml").write_text(TINY_TRAIN)
        (base / "tune.yaml").write_text(yaml.safe_dump(TUNE))
        render = ("--train", 160, "--test", 40, "--size", "160x100", "--seed", 1)
        commands = {
            "render": lambda f: satpose("render", f, *render, "--no-progress"),
            "train": lambda f: satpose(
                "train", data, "--out", f, "-c", base / "tiny.yaml", "--no-progress"
            ),
            "tune": lambda f: satpose(
                "tune",
                base / "tune.yaml",
                "--study",
                "faults",
                "--out",
                f,
                "--no-report",
                "--no-progress",
            ),
        }
        compares = {"render": compare_render, "train": compare_train, "tune": compare_tune}
        rows = []
        for name in args.stages.split(","):
            t0 = time.perf_counter()
            rows.append(stage(name, base, commands[name], compares[name], args.kills, rng))
            print(f"# {name}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        print_fault_table(rows, args)
        if not args.no_inputs:
            if not (base / "train-ref").is_dir():  # the inputs need a trained run
                stage("train", base, commands["train"], compares["train"], 0, rng)
            print_input_table(bad_input_rows(base, data, base / "train-ref", base / "tiny.yaml"))


def print_fault_table(rows: list[dict], args: argparse.Namespace) -> None:
    print(f"\nFault table (SIGKILL at random moments, seed {args.seed}, >= {args.kills} a stage)\n")
    print(
        "| stage | faults injected | survived | episodes | lost | duplicated / left over "
        "| different | uninterrupted run | faulted runs |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['stage']} | {r['injected']} | {r['survived']} | {r['episodes']} | "
            f"{len(r['lost'])} | {len(r['extra'])} | {len(r['differs'])} | "
            f"{r['t_ref']:.1f} s | {r['t_faults']:.0f} s |"
        )
    for r in rows:
        for key in ("lost", "extra", "differs"):
            for item in r[key][:10]:
                print(f"- {r['stage']} {key}: {item}")


def print_input_table(rows: list[tuple[str, str, int, str]]) -> None:
    print("\nBad inputs (exit code and the message each gets)\n")
    print("| kind | input | exit | message |")
    print("|---|---|---|---|")
    for kind, what, code, msg in rows:
        print(f"| {kind} | {what} | {code} | {msg.replace('|', '/')} |")


if __name__ == "__main__":
    main()
