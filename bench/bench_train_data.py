"""Training throughput of `satpose train` on image datasets and on crop datasets.

For each ``--data`` folder (a SPEED-layout dataset, or a crop folder written by
``satpose render --crops`` / ``--cut-from``), with the quick preset and ``--config``
merged over it: training images per second of short runs (``runtime.max_steps``),
timed between the first and last logged steps (the setup and the first steps left
out), and the CPU time per image of the main process (the networks) and of its data
workers; ``--repeats`` runs each, interleaved (a load trend spreads over all).

Prints numbers with the load averages (``/proc/loadavg``) before and after; writes
OUT/train_data.json; nothing is asserted.

    python bench/bench_train_data.py --data DATA --data CROPS \
        --config configs/tango-quick/keypoints-160.yaml --steps 60
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import time
from pathlib import Path


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def _cpu_seconds(pid: int) -> float:
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def train_rate(cfg, data: Path, out: Path, steps: int) -> dict[str, float]:
    """Images per second between the first and last logged steps of a short run, and
    each process's CPU seconds per image over the same span."""
    from satpose.config import apply_overrides
    from satpose.training.api import train_run

    c = apply_overrides(
        cfg,
        {
            "runtime.max_steps": steps,
            "runtime.log_every": 5,
            "runtime.minutes": None,
            "runtime.fit_to_minutes": False,
        },
    )
    marks: list[tuple[float, dict[int, float]]] = []
    done = threading.Event()

    def sample() -> None:  # CPU time of this process and its workers, twice a second
        while not done.wait(0.5):
            pids = [os.getpid(), *_children(os.getpid())]
            marks.append((time.monotonic(), {p: _cpu_seconds(p) for p in pids}))

    watcher = threading.Thread(target=sample, daemon=True)
    watcher.start()
    run = out / f"run-{data.name}"
    train_run(data, run, c, progress=False, overwrite=True)  # no validation: no score
    done.set()
    watcher.join()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(run / "tb"))
    ea.Reload()
    ev = [e for e in ea.Scalars("train/loss") if e.step >= 10]
    span = ev[-1].wall_time - ev[0].wall_time
    n_img = (ev[-1].step - ev[0].step) * c.data.batch_size
    res = {"images_per_s": n_img / span, "steps_timed": ev[-1].step - ev[0].step}
    # CPU per image over the timed span (wall clock of the events = time.time())
    shift = time.time() - time.monotonic()
    inside = [m for m in marks if ev[0].wall_time <= m[0] + shift <= ev[-1].wall_time]
    if len(inside) >= 2:
        (t0, a), (t1, b) = inside[0], inside[-1]
        rate = res["images_per_s"] * (t1 - t0)
        main = b.get(os.getpid(), 0.0) - a.get(os.getpid(), 0.0)
        workers = sum(b[p] - a.get(p, b[p]) for p in b if p != os.getpid())
        res["main_cpu_ms_per_image"] = 1e3 * main / rate
        res["worker_cpu_ms_per_image"] = 1e3 * workers / rate
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, action="append", required=True, help="repeatable")
    ap.add_argument("--config", type=Path, default=None, help="merged over the quick preset")
    ap.add_argument("--max-images", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=60, help="training steps per run")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each folder, interleaved")
    ap.add_argument("--out", type=Path, default=Path("bench-train-data"))
    args = ap.parse_args(argv)

    import torch

    from satpose.config import apply_overrides, resolve_config

    torch.set_num_threads(1)
    cfg = resolve_config("quick", args.config)
    cfg = apply_overrides(cfg, {"data.max_train_images": args.max_images})
    args.out.mkdir(parents=True, exist_ok=True)
    report: dict = {"load_before": loadavg(), "config": str(args.config), "train": []}
    for _ in range(args.repeats):
        for data in args.data:
            r = train_rate(cfg, data, args.out, args.steps)
            r.update(data=str(data), load=loadavg())
            report["train"].append(r)
            cpu = ""
            if "main_cpu_ms_per_image" in r:
                cpu = (
                    f"  CPU/image: main {r['main_cpu_ms_per_image']:.0f} ms, "
                    f"workers {r['worker_cpu_ms_per_image']:.0f} ms"
                )
            print(f"{data}: {r['images_per_s']:.2f} img/s{cpu}  (load {r['load']})")
    report["load_after"] = loadavg()
    print(f"\nload average before {report['load_before']}, after {report['load_after']}")
    (args.out / "train_data.json").write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
