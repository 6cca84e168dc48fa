"""The own-spacecraft acceptance bench: its object reads cleanly in every format, its
results section shows each figure beside its target, and the page quotes it."""

from __future__ import annotations

import importlib.util
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "own_spacecraft.md"


def _module(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def bench():
    yield _module("bench_own", ROOT / "bench" / "bench_own_spacecraft.py")
    sys.modules.pop("bench_own", None)


@pytest.fixture(scope="module")
def results():
    yield _module("bench_results_own", ROOT / "bench" / "results.py")
    sys.modules.pop("bench_results_own", None)


@pytest.mark.parametrize("fmt", ["glb", "obj", "stl"])
def test_the_bench_object_reads_without_warnings_in_each_format(bench, fmt, tmp_path) -> None:
    pytest.importorskip("trimesh")
    from satpose.spacecraft.mesh_file import MLI, ROD, SOLAR, STRUCTURE, load_mesh_spacecraft

    mesh, kp_file, kp = bench.write_object(tmp_path, fmt)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no millimetre or off-surface warning
        sc, m = load_mesh_spacecraft(mesh, kp_file)
    assert sc.n_keypoints == 12 and np.allclose(sc.keypoints, kp, atol=1e-6)
    assert np.allclose(sc.extent, (0.8, 3.0, 1.4), atol=1e-6)
    named = {MLI, SOLAR, ROD, STRUCTURE} if fmt != "stl" else {MLI, SOLAR}  # STL: by shape
    assert set(np.unique(m.materials)) == named


def test_the_results_section_shows_each_figure_beside_its_target(bench, results) -> None:
    lab = {"labels": 4, "keypoint_error_max_px": 0.7, "box_iou_median": 0.95, "box_iou_min": 0.9}
    pred = {"test_images": 2, "predicted": 2, "failed": 0, "images_with_12_keypoints": 2}
    rows = bench.verdicts(lab, pred)
    assert [r["met"] for r in rows] == [False, True, True]
    body = "\n".join(results.BY_NAME["own-spacecraft"].body({"figures": rows, "labels": lab}))
    assert "| 0.7 | <= 0.5 | NOT met |" in body and "| 2 of 2 | 2 of 2 | met |" in body


def test_the_page_is_linked_and_quotes_the_results_page() -> None:
    text = PAGE.read_text()
    assert "(docs/own_spacecraft.md)" in (ROOT / "README.md").read_text()
    assert "\n## Measured: the built-in relay\n" in text
    quoted = [ln for ln in text.splitlines() if ln.endswith(("| met |", "| NOT met |"))]
    assert len(quoted) == 3
    page = (ROOT / "docs" / "results.md").read_text()
    assert all(ln in page for ln in quoted), "docs/own_spacecraft.md: rerun-stale figures"
