"""Acceptance check of "bring your own spacecraft", end to end through the command line.

In ``--work`` (default runs/own-spacecraft) it

1. writes a spacecraft satpose has never seen, built from trimesh primitives (a
   cylinder bus, two box solar panels on strut rods, a cone antenna; about 3 x 0.8 x
   1.4 m, metres, body frame, named materials), as ``--format`` (glb by default), and
   12 body-frame keypoints on its corners and tips as a JSON list;
2. ``satpose render DATA --mesh M --keypoints K --train N --test N --size 960x600``;
3. measures the labels: the largest distance of any label's 2-D keypoints from
   ``project_points`` of the given keypoints under its pose (camera.json's camera;
   target at most 0.5 px), and the median over images of the IoU of the mask's box
   against the box of the mesh's projected vertices within the image (at least 0.9);
4. ``satpose train DATA --minutes 1`` (the default preset, from random weights) and
   ``satpose predict RUN DATA/images/test``, with no mesh flag, and counts the
   keypoints per image in the output (12 on every image).

It prints each figure beside its target and "met" / "NOT met"; ``--json FILE`` writes
them (paths relative to the work folder). The folders it makes in ``--work`` (data,
run) are replaced on every run. Exit code 0; with ``--strict`` 1 when a target is not met.

    python bench/bench_own_spacecraft.py --work runs/own-spacecraft --json own.json
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import trimesh

FORMATS = ("glb", "obj", "stl", "ply")
KP_TARGET_PX, IOU_TARGET = 0.5, 0.9
N_KEYPOINTS = 12
# the object (m): bus radius and height, strut length, panel size, antenna cone
BUS_R, BUS_H = 0.4, 1.0
STRUT, PANEL_X, PANEL_Y, PANEL_T = 0.2, 0.7, 0.9, 0.02
CONE_R, CONE_H = 0.25, 0.4


def build_mesh() -> tuple[trimesh.Scene, np.ndarray]:
    """The object as a trimesh Scene of named parts (body frame: z up the bus axis,
    origin at the bus's bottom face) and its 12 keypoints (12, 3)."""
    import trimesh
    from trimesh.visual import TextureVisuals
    from trimesh.visual.material import PBRMaterial

    colour = {"mli": (200, 160, 60), "antenna": (220, 220, 220), "strut_metal": (150, 150, 160)}
    colour["solar_cells"] = (30, 40, 90)  # distinct colours: trimesh merges equal materials

    def part(mesh: trimesh.Trimesh, material: str, shift) -> trimesh.Trimesh:
        mesh.apply_translation(shift)
        rgba = (*colour[material], 255)
        mesh.visual = TextureVisuals(material=PBRMaterial(name=material, baseColorFactor=rgba))
        return mesh

    zc = BUS_H / 2
    y_in = BUS_R + STRUT  # the panels' inner edge
    y_mid = y_in + PANEL_Y / 2
    parts = {"bus": part(trimesh.creation.cylinder(BUS_R, BUS_H, sections=48), "mli", (0, 0, zc))}
    cone = trimesh.creation.cone(CONE_R, CONE_H, sections=32)
    parts["antenna"] = part(cone, "antenna", (0, 0, BUS_H))
    for side, s in (("left", -1), ("right", 1)):
        strut = trimesh.creation.cylinder(0.02, STRUT + 0.05, sections=12)
        strut.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
        parts[f"strut_{side}"] = part(strut, "strut_metal", (0, s * (BUS_R + STRUT / 2), zc))
        box = trimesh.creation.box(extents=[PANEL_X, PANEL_Y, PANEL_T])
        parts[f"panel_{side}"] = part(box, "solar_cells", (0, s * y_mid, zc))
    scene = trimesh.Scene()
    for name, mesh in parts.items():
        scene.add_geometry(mesh, geom_name=name)
    x, t, y_out = PANEL_X / 2, PANEL_T / 2, y_in + PANEL_Y
    kp = [(sx * x, sy * y, zc + t) for sy in (-1, 1) for y in (y_in, y_out) for sx in (-1, 1)]
    kp.append((0.0, 0.0, BUS_H + CONE_H))  # the antenna's tip
    kp += [(BUS_R * np.cos(a), BUS_R * np.sin(a), 0.0) for a in np.radians([0.0, 120.0, 240.0])]
    return scene, np.asarray(kp, dtype=np.float64)


def write_object(work: Path, fmt: str) -> tuple[Path, Path, np.ndarray]:
    """The mesh file and keypoint JSON in ``work``, and the keypoints."""
    scene, kp = build_mesh()
    mesh = work / f"pinwheel.{fmt}"
    if fmt in ("stl", "ply"):  # no parts or materials: satpose tells panels by shape
        import trimesh

        whole = scene.to_geometry()
        trimesh.Trimesh(whole.vertices, whole.faces, process=False).export(mesh)
    else:
        scene.export(mesh)
    keypoints = work / "pinwheel_keypoints.json"
    keypoints.write_text(json.dumps(np.round(kp, 6).tolist()) + "\n")
    return mesh, keypoints, kp


def satpose(work: Path, *args: str) -> tuple[str, float]:
    """Run ``satpose ARGS`` (this interpreter's); the command as shown (work-relative)
    and its wall time (s)."""
    shown = "satpose " + " ".join(args).replace(str(work), work.name)
    print(f"+ {shown}", flush=True)
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-m", "satpose", *args], check=True)
    return shown, time.monotonic() - t0


def label_figures(data: Path, mesh: Path, kp: np.ndarray) -> dict:
    """The labels' keypoint error (px, max over labels and keypoints) and the median
    IoU of the mask's box against the projected vertices' box within the image."""
    import trimesh

    from satpose.data.boxes import mask_bbox
    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.geometry import Camera, bbox_of_points, project_points
    from satpose.metrics import bbox_iou

    cam = Camera.from_json(data / "camera.json")
    verts = trimesh.load(str(mesh), force="mesh").vertices
    ds = Dataset.open(data)
    worst, ious, n = 0.0, [], 0
    lim = np.array([-0.5, -0.5, cam.width - 0.5, cam.height - 0.5])
    for split in ("train", "test"):
        sp = ds.split(split)
        for lb in sp.labels:
            n += 1
            given = np.asarray(lb.extra["keypoints"], dtype=np.float64)
            want = project_points(kp, lb.q, lb.r, cam)
            worst = max(worst, float(np.nanmax(np.linalg.norm(given - want, axis=1))))
            box = mask_bbox(read_gray(sp.mask_path(lb)) > 0)
            vbox = bbox_of_points(project_points(verts, lb.q, lb.r, cam))
            vbox = np.concatenate([np.maximum(vbox[:2], lim[:2]), np.minimum(vbox[2:], lim[2:])])
            ious.append(0.0 if box is None else float(bbox_iou(np.asarray(box), vbox)))
    return {
        "labels": n,
        "keypoint_error_max_px": worst,
        "box_iou_median": float(np.median(ious)),
        "box_iou_min": float(np.min(ious)),
    }


def predict_figures(preds: Path, n_images: int) -> dict:
    """Keypoints per image in ``preds``'s JSON: images with all 12, the counts seen."""
    doc = json.loads(preds.read_text())
    counts = [len(p.get("keypoints") or []) for p in doc["predictions"]]
    return {
        "test_images": n_images,
        "predicted": len(counts),
        "failed": len(doc.get("failed", [])),
        "images_with_12_keypoints": sum(c == N_KEYPOINTS for c in counts),
        "keypoint_counts": sorted(set(counts)),
        "spacecraft": doc.get("spacecraft"),
    }


def verdicts(lab: dict, pred: dict) -> list[dict]:
    """Each figure beside its target."""
    n, got = pred["test_images"], pred["images_with_12_keypoints"]
    return [
        {
            "figure": "label keypoints vs projected given keypoints, max (px)",
            "value": lab["keypoint_error_max_px"],
            "target": f"<= {KP_TARGET_PX}",
            "met": lab["keypoint_error_max_px"] <= KP_TARGET_PX,
        },
        {
            "figure": "mask box IoU vs projected mesh vertices' box, median",
            "value": lab["box_iou_median"],
            "target": f">= {IOU_TARGET}",
            "met": lab["box_iou_median"] >= IOU_TARGET,
        },
        {
            "figure": f"test images with {N_KEYPOINTS} predicted keypoints",
            "value": f"{got} of {n}",
            "target": f"{n} of {n}",
            "met": got == n and pred["predicted"] == n,
        },
    ]


def _value(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("runs/own-spacecraft"))
    ap.add_argument("--format", choices=FORMATS, default="glb", help="the mesh file's format")
    ap.add_argument("--n", type=int, default=24, help="training and test images each")
    ap.add_argument("--size", default="960x600")
    ap.add_argument("--seed", type=int, default=4242)
    ap.add_argument("--minutes", type=float, default=1.0, help="satpose train's cap")
    ap.add_argument("--json", type=Path, help="write the figures to this file")
    ap.add_argument("--strict", action="store_true", help="exit 1 when a target is not met")
    a = ap.parse_args(argv)
    work = a.work
    work.mkdir(parents=True, exist_ok=True)
    data, run, preds = work / "data", work / "run", work / "preds"
    for old in (data, run):
        shutil.rmtree(old, ignore_errors=True)
    mesh, kp_file, kp = write_object(work, a.format)
    n = str(a.n)
    steps = [
        satpose(work, "render", str(data), "--mesh", str(mesh), "--keypoints", str(kp_file),
                "--train", n, "--test", n, "--size", a.size, "--seed", str(a.seed),
                "--no-progress"),
        satpose(work, "train", str(data), "--minutes", f"{a.minutes:g}", "--out", str(run),
                "--no-progress"),
        satpose(work, "predict", str(run), str(data / "images" / "test"), "--out", str(preds)),
    ]  # fmt: skip
    lab = label_figures(data, mesh, kp)
    pred = predict_figures(preds.with_name(preds.name + ".json"), a.n)
    rows = verdicts(lab, pred)
    print(f"\nown spacecraft: {mesh.name}, {a.n} + {a.n} images at {a.size}, seed {a.seed}")
    for r in rows:
        state = "met" if r["met"] else "NOT met"
        print(f"  {r['figure']:<56} {_value(r['value']):>9}  target {r['target']:<9} {state}")
    print(f"  keypoint counts seen: {pred['keypoint_counts']}; failed images: {pred['failed']}")
    if a.json:
        report = {
            "mesh": mesh.name,
            "format": a.format,
            "n_train": a.n,
            "n_test": a.n,
            "size": a.size,
            "seed": a.seed,
            "train_minutes": a.minutes,
            "labels": lab,
            "predict": pred,
            "figures": rows,
            "commands": [s for s, _ in steps],
            "wall_s": [round(t, 1) for _, t in steps],
        }
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(report, indent=2) + "\n")
    return 1 if a.strict and not all(r["met"] for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
