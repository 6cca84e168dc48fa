"""Generalisation across domains: a model's scores per image domain and background.

Renders (once, into ``--work``) test sets of ``--n`` images at ``--size`` in five
domains, evaluates the model on each with ``satpose evaluate`` and prints, per domain
and per background (black sky / Earth): images, SPEED score and its ratio to the
in-domain one, box IoU median, median rotation error, share over 90 deg and median
relative translation error, beside the domain issue's targets (the ratio at most 2x,
Earth-background IoU median >= 0.85).

- ``speed``: satpose's SPEED-like look (the in-domain reference);
- ``random``: the randomised training appearance (``--appearance random``);
- ``heldout``: the held-out Earth family and materials (``--appearance heldout``),
  never drawn for training;
- ``lightbox``: the SPEED+-style lamp-lit domain (``--layout speedplus``);
- ``composite``: the ``speed`` images' spacecraft composited, by their masks, over
  held-out backgrounds (``satpose render --backgrounds`` of the held-out look): the
  same spacecraft against an Earth the model never saw.

Rendering runs in ``satpose render`` processes (an OpenGL context and torch do not
share a process well); nothing is asserted. Writes WORK/domains.json.

    python bench/bench_domains.py --model tango-quick --n 200 --work bench-domains
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

DOMAINS = ("speed", "random", "heldout", "lightbox", "composite")
RATIO_TARGET, IOU_TARGET = 2.0, 0.85


def satpose(*args: str) -> None:
    cmd = [sys.executable, "-m", "satpose", *args]
    print("+ satpose " + " ".join(args), flush=True)
    subprocess.run(cmd, check=True)


def render_sets(work: Path, n: int, size: str, seed: int) -> dict[str, tuple[Path, str]]:
    """Each domain's dataset and split (rendered when missing)."""
    common = ["--size", size, "--workers", "0", "--no-progress"]
    plan = {
        "speed": (["--test", str(n), "--appearance", "speed"], "test"),
        "random": (["--test", str(n), "--appearance", "random"], "test"),
        "heldout": (["--test", str(n), "--appearance", "heldout", "--backgrounds", str(n)], "test"),
        "lightbox": (["--train", "1", "--test", str(n), "--layout", "speedplus"], "lightbox/test"),
    }
    out = {}
    for k, (name, (args, split)) in enumerate(plan.items()):
        folder = work / name
        if not (folder / ".done").is_file():
            satpose("render", str(folder), *args, *common, "--seed", str(seed + k), "--overwrite")
            (folder / ".done").write_text("")
        out[name] = (folder, split)
    out["composite"] = (
        composite_set(work, work / "speed", work / "heldout" / "backgrounds"),
        "test",
    )
    return out


def composite_set(work: Path, source: Path, backgrounds: Path) -> Path:
    """The ``source`` test images' spacecraft over the held-out backgrounds (image i
    over background i), with the same labels and masks."""
    import cv2

    from satpose.data.images import list_images, read_gray
    from satpose.data.layout import Dataset
    from satpose.training.background_swap import composite

    out = work / "composite"
    if (out / ".done").is_file():
        return out
    shutil.rmtree(out, ignore_errors=True)
    (out / "images" / "test").mkdir(parents=True)
    for f in ("camera.json", "test.json"):
        shutil.copyfile(source / f, out / f)
    shutil.copytree(source / "masks", out / "masks")
    split = Dataset.open(source).split("test")
    bgs = list_images([backgrounds])
    for i, lb in enumerate(split.labels):
        img = read_gray(split.image_path(lb))
        mask = read_gray(split.mask_path(lb))
        bg = read_gray(bgs[i % len(bgs)])
        if bg.shape != img.shape:
            bg = cv2.resize(bg, img.shape[::-1], interpolation=cv2.INTER_AREA)
        path = out / "images" / "test" / lb.filename
        cv2.imwrite(str(path), composite(img, mask, bg), [cv2.IMWRITE_JPEG_QUALITY, 95])
    # every image now has the held-out Earth (or sky) behind it: relabel the background
    labels = json.loads((out / "test.json").read_text())
    names = [p.name for p in bgs]
    index = json.loads((backgrounds / "backgrounds.json").read_text())
    kind = {r["filename"]: r["background"] for r in index}
    for i, row in enumerate(labels):
        row["background"] = kind.get(names[i % len(names)], row.get("background"))
    (out / "test.json").write_text(json.dumps(labels))
    (out / ".done").write_text("")
    return out


def row(name: str, bg: str, s: dict, ref: float | None) -> dict:
    t2 = s["table2"]
    score = s.get("speed_score")
    return {
        "domain": name,
        "background": bg,
        "n": s["n"],
        "speed_score": score,
        "ratio": None if score is None or not ref else score / ref,
        "median_iou": t2.get("median_iou"),
        "median_rot_deg": t2.get("median_rot_deg"),
        "share_rot_over_90": s.get("share_rot_over_90"),
        "median_t_rel": s.get("median_t_rel"),
        **flag_counts(s.get("flags"), s["n"]),
    }


def flag_counts(flags: dict | None, n: int) -> dict:
    """What ``flagged`` caught (a calibrated model's ``metrics.json`` ``flags``): the
    images over its angle, those flagged among them, and the same for the others (an
    older file without the counts: from its shares)."""
    if not flags or flags.get("flagged_wrong") is None:
        return {}
    n_wrong = flags["n_wrong"]
    if "n_flagged_wrong" in flags:
        fw, n_right, fr = flags["n_flagged_wrong"], flags["n_right"], flags["n_flagged_right"]
    else:
        n_right = n - n_wrong
        fw = round(flags["flagged_wrong"] * n_wrong)
        fr = round((flags["flagged_right"] or 0.0) * n_right)
    return {"n_wrong": n_wrong, "flagged_wrong_n": fw, "n_right": n_right, "flagged_right_n": fr}


def pooled_flags(rows: list[dict]) -> str | None:
    """The flags over every domain's images together, as a line."""
    alls = [r for r in rows if r["background"] == "all" and "n_wrong" in r]
    if not alls:
        return None
    w, fw = sum(r["n_wrong"] for r in alls), sum(r["flagged_wrong_n"] for r in alls)
    g, fg = sum(r["n_right"] for r in alls), sum(r["flagged_right_n"] for r in alls)
    return (
        f"flagged over all domains: {fw} of the {w} poses over its angle ({fw / max(w, 1):.2%}, "
        f"target >= 80 %), {fg} of the {g} others ({fg / max(g, 1):.2%}, target <= 5 %)"
    )


def fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="tango-quick", help="a shipped model, run or export")
    ap.add_argument("--n", type=int, default=200, help="test images per domain")
    ap.add_argument("--size", default="960x600")
    ap.add_argument("--seed", type=int, default=7100)
    ap.add_argument("--work", type=Path, default=Path("bench-domains"))
    a = ap.parse_args(argv)
    a.work.mkdir(parents=True, exist_ok=True)
    sets = render_sets(a.work, a.n, a.size, a.seed)
    tag = Path(a.model).name
    rows, ref = [], None
    for name in DOMAINS:
        data, split = sets[name]
        ev = a.work / "eval" / tag / name
        satpose("evaluate", a.model, str(data), "--split", split, "--out", str(ev), "--overwrite")
        m = json.loads((ev / "metrics.json").read_text())
        ref = m["speed_score"] if name == "speed" else ref
        rows.append(row(name, "all", m, ref))
        for bg, s in (m.get("by_background") or {}).items():
            rows.append(row(name, bg, s, ref))
    print(f"\n{a.model} on {a.n} images per domain at {a.size} (targets: ratio <= 2, "
          f"Earth IoU median >= {IOU_TARGET})")  # fmt: skip
    print(f"{'domain':<10} {'background':<10} {'n':>4} {'SPEED':>8} {'ratio':>6} "
          f"{'IoU med':>8} {'rot med':>8} {'>90 deg':>8} {'t rel med':>9}")  # fmt: skip
    for r in rows:
        print(
            f"{r['domain']:<10} {r['background']:<10} {r['n']:>4} {fmt(r['speed_score'], '8.4f')} "
            f"{fmt(r['ratio'], '6.2f')} {fmt(r['median_iou'], '8.4f')} "
            f"{fmt(r['median_rot_deg'], '8.2f')} {fmt(r['share_rot_over_90'], '8.1%')} "
            f"{fmt(r['median_t_rel'], '9.2%')}"
        )
    pooled = pooled_flags(rows)
    if pooled:
        print(pooled)
    report = {"model": a.model, "n": a.n, "size": a.size, "seed": a.seed, "rows": rows}
    report["flags"] = pooled
    (a.work / f"domains-{tag}.json").write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
