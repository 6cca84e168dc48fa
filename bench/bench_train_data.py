"""Training data throughput with and without the window cache (``data.cache``).

On a dataset's training split (``--max-images`` of it), with the quick preset and
``--config`` merged over it:

1. builds the window cache (timed; a second run finds it built);
2. items per second of the training dataset in one process, from the images and
   from the cache, in alternating rounds, with the config's augmentation and without
   it (what is left is decoding, resampling and targets);
3. with ``--steps``, training images per second of short runs (``runtime.max_steps``)
   of the same config with ``data.cache`` false and true (``--repeats`` pairs, in
   the order false, true, true, false, ...), timed between the first and last
   logged steps (the setup, the cache build and the first steps left out), and the
   CPU time per image of the main process (the networks) and of its data workers.

Prints numbers with the load averages (``/proc/loadavg``) before and after; writes
OUT/train_data.json; nothing is asserted.

    python bench/bench_train_data.py --data DATA --config configs/tango-quick-long.yaml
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


def item_rates(cfg, data: Path, n: int, rounds: int) -> dict[str, float]:
    """Items per second of the image and cached datasets (median of ``rounds``)."""
    import numpy as np
    from satpose.training.cached_data import CachedPoseTrainDataset
    from satpose.training.window_cache import ensure_window_cache

    from satpose.config import apply_overrides
    from satpose.data.layout import Dataset
    from satpose.training.torch_data import PoseTrainDataset

    ds = Dataset.open(data)
    sp = ds.split(cfg.data.train_split)
    labels = [lb for lb in sp.labels if lb.has_pose][: cfg.data.max_train_images]
    t0 = time.perf_counter()
    cache = ensure_window_cache(sp, labels, ds.camera, cfg, data / "bench-run", progress=True)
    out = {"cache_open_or_build_s": time.perf_counter() - t0, "cache_folder": str(cache.folder)}
    out["cache_bytes"] = sum(f.stat().st_size for f in cache.folder.glob("*.npy"))
    for aug in (True, False):
        c = apply_overrides(cfg, {"data.augment.enabled": aug})
        kw = {"seed": 0, "mask_path": sp.mask_path}
        sets = {
            "image": PoseTrainDataset(labels, sp.image_path, ds.camera, c, **kw),
            "cache": CachedPoseTrainDataset(labels, sp.image_path, ds.camera, c, cache=cache, **kw),
        }
        times: dict[str, list[float]] = {k: [] for k in sets}
        for r in range(rounds):
            idx = range(r * n, (r + 1) * n)
            for name, d in sets.items():
                t = time.perf_counter()
                for i in idx:
                    d[i % len(d)]
                times[name].append(n / (time.perf_counter() - t))
        for name, v in times.items():
            out[f"{name}_items_per_s{'' if aug else '_no_augment'}"] = float(np.median(v))
    return out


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


def train_rate(cfg, data: Path, out: Path, cache: bool, steps: int) -> dict[str, float]:
    """Images per second between the first and last logged steps of a short run, and
    each process's CPU seconds per image over the same span."""
    from satpose.config import apply_overrides
    from satpose.training.api import train_run

    c = apply_overrides(
        cfg,
        {
            "data.cache": cache,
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
    run = out / f"run-cache-{cache}"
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
    ap.add_argument("--data", type=Path, required=True, help="a dataset (SPEED layout)")
    ap.add_argument("--config", type=Path, default=None, help="merged over the quick preset")
    ap.add_argument("--max-images", type=int, default=2000)
    ap.add_argument("--items", type=int, default=40, help="items per round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=0, help="training steps per run (0: none)")
    ap.add_argument("--repeats", type=int, default=1, help="pairs of runs (false/true), ABBA")
    ap.add_argument("--out", type=Path, default=Path("bench-train-data"))
    args = ap.parse_args(argv)

    import torch

    from satpose.config import apply_overrides, resolve_config

    torch.set_num_threads(1)
    cfg = resolve_config("quick", args.config)
    cfg = apply_overrides(cfg, {"data.max_train_images": args.max_images})
    args.out.mkdir(parents=True, exist_ok=True)
    report: dict = {"load_before": loadavg(), "data": str(args.data), "config": str(args.config)}
    report["items"] = item_rates(cfg, args.data, args.items, args.rounds)
    it = report["items"]
    print(f"\nitems per second, one process ({args.items} items x {args.rounds} rounds):")
    for aug in ("", "_no_augment"):
        a, b = it[f"image_items_per_s{aug}"], it[f"cache_items_per_s{aug}"]
        what = "with augmentation" if not aug else "augmentation off"
        print(f"  {what:<18} image {a:6.1f}   cache {b:6.1f}   ({b / a:.1f}x)")
    print(f"  cache: {it['cache_bytes'] / 1e6:.0f} MB in {it['cache_folder']}")
    if args.steps:
        report["train"] = []
        order = [False, True, True, False] * args.repeats  # ABBA: a load trend cancels
        for cache in order[: 2 * args.repeats]:
            r = train_rate(cfg, args.data, args.out, cache, args.steps)
            r.update(cache=cache, load=loadavg())
            report["train"].append(r)
            cpu = ""
            if "main_cpu_ms_per_image" in r:
                cpu = (
                    f"  CPU/image: main {r['main_cpu_ms_per_image']:.0f} ms, "
                    f"workers {r['worker_cpu_ms_per_image']:.0f} ms"
                )
            print(
                f"training, data.cache={str(cache).lower()}: {r['images_per_s']:.2f} img/s"
                f"{cpu}  (load {r['load']})"
            )
    report["load_after"] = loadavg()
    print(f"\nload average before {report['load_before']}, after {report['load_after']}")
    (args.out / "train_data.json").write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
