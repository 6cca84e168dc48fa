"""Appearances: the speed look unchanged, the randomised one deterministic, each Earth
family its own look, the held-out family and materials never drawn for training,
configuration errors named in one line, the camera's new effects, backgrounds."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from satpose.errors import SatposeError
from satpose.geometry import Camera
from satpose.locks import LOCK_DIR
from satpose.render.appearance import (
    HELDOUT,
    MATERIALS,
    RANDOM,
    SPACECRAFT_KEYS,
    draw_scene,
    load_appearance,
    parse_appearance,
)
from satpose.render.earth_look import FAMILIES, FAMILY_RANGES, HELDOUT_FAMILY, draw_earth_look
from satpose.render.scene import SYNTHETIC, Earth, SceneParams, image_rng

SMALL = (160, 100)
REFERENCE = Path(__file__).parent / "data" / "speed_reference.json"


def _all_files(root: Path) -> dict[str, bytes]:
    files = (p for p in root.rglob("*") if p.is_file() and LOCK_DIR not in p.parts)
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in files}


@pytest.fixture(scope="module")
def renderer():
    from satpose.render import Renderer

    r = Renderer(Camera.speed(), (320, 200))
    yield r
    r.release()


# -- the speed look is today's ------------------------------------------------------------
def test_speed_appearance_reproduces_the_images_rendered_before_appearances(tmp_path):
    """Byte for byte the images and masks of the renderer before appearances existed
    (digests made with that code), where Mesa, OpenCV and numpy are the same builds."""
    import moderngl

    from satpose.render import render_dataset

    ref = json.loads(REFERENCE.read_text())
    ctx = moderngl.create_standalone_context(backend="egl")
    info = {
        "gl_renderer": ctx.info["GL_RENDERER"],
        "gl_version": ctx.info["GL_VERSION"],
        "opencv": cv2.__version__,
        "numpy": np.__version__,
    }
    ctx.release()
    if info != ref["info"]:
        pytest.skip(f"pixels depend on the build: reference made with {ref['info']}, not {info}")
    render_dataset(
        tmp_path / "speed960", n_train=6, n_test=2, size=(960, 600), seed=3, progress=False
    )
    render_dataset(
        tmp_path / "plus320",
        n_train=4,
        n_val=1,
        n_test=2,
        layout="speedplus",
        size=(320, 200),
        seed=1,
        progress=False,
        appearance="speed",
    )
    got = {
        f"{root}/{p.relative_to(tmp_path / root).as_posix()}": hashlib.sha256(
            p.read_bytes()
        ).hexdigest()
        for root in ("speed960", "plus320")
        for p in sorted((tmp_path / root).rglob("*"))
        if p.is_file() and p.suffix in (".jpg", ".png")
    }
    assert got == ref["files"]


# -- the randomised look ------------------------------------------------------------------
def test_random_appearance_same_seed_same_bytes_any_workers(tmp_path):
    from satpose.data.labels import read_labels
    from satpose.render import render_dataset

    kw = dict(n_train=6, n_test=2, size=SMALL, seed=4, progress=False, appearance="random")
    a = _all_files(render_dataset(tmp_path / "a", **kw))
    b = _all_files(render_dataset(tmp_path / "b", workers=2, **kw))
    for k in (1, 2):
        render_dataset(tmp_path / "c", shard=(k, 2), **kw)
    assert a == b == _all_files(tmp_path / "c")
    speed = _all_files(render_dataset(tmp_path / "s", **{**kw, "appearance": "speed"}))
    assert speed["images/train/img000001.jpg"] != a["images/train/img000001.jpg"]
    labels = read_labels(tmp_path / "a" / "train.json")
    assert {lb.extra["appearance"] for lb in labels} == {"random"}
    for lb in labels:
        fam = lb.extra.get("earth_family")
        assert (fam is not None) == (lb.extra["background"] == "earth")
        assert fam is None or fam in RANDOM.families
    manifest = json.loads((tmp_path / "a" / ".render" / "manifest.json").read_text())
    assert manifest["appearance"]["name"] == "random"
    with pytest.raises(SatposeError, match="other parameters"):  # no resume into another look
        render_dataset(tmp_path / "a", **{**kw, "appearance": "heldout"})


def _earth_scene(look) -> SceneParams:
    """A lit Earth filling the view (nadir, sun behind the camera) with ``look``."""
    earth = Earth((0.0, 0.0, 1.0), 500.0, tuple(np.eye(3).ravel()))
    return SceneParams(earth=earth, sun=(0.0, -0.3, -0.954), earth_look=look)


def _stats(img: np.ndarray) -> np.ndarray:
    """Texture statistics of a sky image: the deepest dip of its autocorrelation
    (cells), mean, relative spread, bright share, edge sharpness, anisotropy of the
    gradients (swirls), fine-to-coarse power, the 10-90 % range."""
    gy, gx = np.gradient(img)
    jxx, jyy, jxy = (gx * gx).mean(), (gy * gy).mean(), (gx * gy).mean()
    aniso = np.sqrt((jxx - jyy) ** 2 + 4 * jxy**2) / (jxx + jyy + 1e-12)
    power = np.abs(np.fft.rfft2(img - img.mean())) ** 2
    f = np.hypot(np.fft.fftfreq(img.shape[0])[:, None], np.fft.rfftfreq(img.shape[1])[None, :])
    fine = power[f > 0.1].sum() / (power[(f > 0.01) & (f <= 0.1)].sum() + 1e-12)
    ac = np.fft.irfft2(power, s=img.shape)
    ac /= ac[0, 0] + 1e-12
    lags = np.arange(2, 40)
    return np.array(
        [
            (0.5 * (ac[0, lags] + ac[lags, 0])).min(),
            img.mean(),
            img.std() / (img.mean() + 1e-3),
            (img > 0.45).mean(),
            np.hypot(gx, gy).mean() / (img.std() + 1e-4),
            aniso,
            np.log(fine + 1e-9),
            np.percentile(img, 90) - np.percentile(img, 10),
        ]
    )


def _earth_image(renderer, family: str, rng: np.random.Generator) -> np.ndarray:
    look = draw_earth_look(rng, family, FAMILY_RANGES[family])
    return renderer.sky_layers(_earth_scene(look)).radiance


def test_each_earth_family_renders_its_own_look(renderer):
    """Over drawn parameters, the image statistics of each family cluster apart: a
    nearest-centroid rule tells the families apart from the statistics alone (chance:
    one in five), and takes each family's images for that family most often."""
    feats = {}
    for k, fam in enumerate(FAMILIES):
        rng = np.random.default_rng([11, k])
        feats[fam] = np.array([_stats(_earth_image(renderer, fam, rng)) for _ in range(10)])
    allf = np.concatenate(list(feats.values()))
    z = {f: (v - allf.mean(axis=0)) / allf.std(axis=0) for f, v in feats.items()}
    centres = {f: v.mean(axis=0) for f, v in z.items()}
    right = 0
    for fam, v in z.items():
        guesses = [min(centres, key=lambda c: np.linalg.norm(x - centres[c])) for x in v]
        right += guesses.count(fam)
        assert max(set(guesses), key=guesses.count) == fam, (fam, guesses)
    assert right / len(allf) >= 0.6
    # two Earths of one family differ too: other bank slots, placement, parameters
    a, b = (_earth_image(renderer, "value", np.random.default_rng(s)) for s in (1, 2))
    assert np.abs(a - b).mean() > 0.02


def test_the_same_earth_look_renders_the_same_pixels(renderer):
    look = draw_earth_look(np.random.default_rng(3), "swirl", FAMILY_RANGES["swirl"])
    a = renderer.sky_layers(_earth_scene(look)).radiance
    renderer.sky_layers(_earth_scene(replace(look, family="cells")))  # another program between
    np.testing.assert_array_equal(a, renderer.sky_layers(_earth_scene(look)).radiance)


def _in(v: float, r: tuple[float, float]) -> bool:
    return r[0] <= v <= r[1]


def test_heldout_family_and_materials_are_never_drawn_for_training():
    cam = Camera.speed().scaled(480, 300)
    fields = {k: f for k, (_, f) in SPACECRAFT_KEYS.items()}
    families = set()
    for i in range(2000):
        s = draw_scene(image_rng(0, "train", i), cam, RANDOM)
        if s.earth_look is not None:
            families.add(s.earth_look.family)
        for key, r in MATERIALS["heldout"].items():
            assert not _in(getattr(s.look, fields[key]), r), (i, key)
        for key, r in MATERIALS["standard"].items():
            assert _in(getattr(s.look, fields[key]), r)
    assert families == set(FAMILIES) - {HELDOUT_FAMILY}
    for i in range(300):
        s = draw_scene(image_rng(0, "test", i), cam, HELDOUT)
        assert s.earth_look is None or s.earth_look.family == HELDOUT_FAMILY
        for key, r in MATERIALS["heldout"].items():
            assert _in(getattr(s.look, fields[key]), r)


def test_speed_and_lightbox_draw_no_appearance():
    from satpose.render.scene import LIGHTBOX, sample_scene

    cam = Camera.speed().scaled(480, 300)
    for i in range(50):
        assert draw_scene(image_rng(1, "t", i), cam, load_appearance("speed")) == sample_scene(
            image_rng(1, "t", i), cam
        )
        box = draw_scene(image_rng(1, "t", i), cam, RANDOM, LIGHTBOX)
        assert box == sample_scene(image_rng(1, "t", i), cam, LIGHTBOX, RANDOM.earth_share)


# -- configuration ------------------------------------------------------------------------
@pytest.mark.parametrize(
    "data, key",
    [
        ({"earth": {"families": {"marble": 1}}}, "earth.families.marble"),
        ({"earth": {"families": ["value", "blue"]}}, "earth.families.blue"),
        ({"colour": 1}, "colour"),
        ({"earth": {"clouds": 1}}, "earth.clouds"),
        ({"camera": {"iso": [1, 2]}}, "camera.iso"),
        ({"earth": {"ranges": {"value": {"fog": 1}}}}, "earth.ranges.value.fog"),
        ({"spacecraft": {"foil_albedo": [0.9, 0.5]}}, "spacecraft.foil_albedo"),
        ({"earth": {"ranges": {"value": {"haze": [0.8, 0.2]}}}}, "earth.ranges.value.haze"),
        ({"camera": {"jpeg_probability": 1.5}}, "camera.jpeg_probability"),
        ({"light": {"glare_probability": -0.1}}, "light.glare_probability"),
        ({"earth_share": 2}, "earth_share"),
        ({"camera": {"noise_var": "high"}}, "camera.noise_var"),
        ({"spacecraft": {"foil_albedo": [0.2, 1.5]}}, "spacecraft.foil_albedo"),
        ({"spacecraft": "golden"}, "spacecraft.golden"),
        ({"extends": "speed", "camera": {}}, "camera"),
        ({"extends": "sunny"}, "extends.sunny"),
        ({"earth": {"families": {"value": 0}}}, "earth.families"),
    ],
)
def test_bad_configuration_is_one_line_naming_the_key(data, key):
    with pytest.raises(SatposeError) as err:
        parse_appearance(data, "mine.yaml", "mine")
    msg = str(err.value)
    assert msg.startswith(f"appearance mine.yaml: {key}: ") and "\n" not in msg


def test_yaml_file_extends_and_overrides(tmp_path):
    f = tmp_path / "cloudy.yaml"
    f.write_text(
        "extends: random\n"
        "earth_share: 0.9\n"
        "earth:\n  families: {swirl: 2, haze: 1}\n"
        "  ranges: {swirl: {cloud_cover: [0.8, 0.95]}}\n"
        "spacecraft: heldout\n"
        "camera: {jpeg_probability: 1.0, jpeg_quality: 50}\n"
    )
    a = load_appearance(f)
    assert a.name == "cloudy" and a.earth_share == 0.9
    assert a.families == {"swirl": 2.0, "haze": 1.0}
    assert a.earth_ranges["swirl"]["cloud_cover"] == (0.8, 0.95)
    assert a.earth_ranges["haze"] == FAMILY_RANGES["haze"]
    assert a.spacecraft == MATERIALS["heldout"]
    assert a.camera["jpeg_quality"] == (50.0, 50.0)
    assert a.camera["noise_var"] == RANDOM.camera["noise_var"]
    s = draw_scene(image_rng(0, "x", 0), Camera.speed(), a)
    assert s.jpeg_quality == 50
    with pytest.raises(SatposeError, match="unknown appearance 'sunny'"):
        load_appearance("sunny")
    with pytest.raises(SatposeError, match="missing.yaml"):
        load_appearance(tmp_path / "missing.yaml")


def test_cli_refuses_a_bad_appearance_before_writing_anything(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("camera:\n  vignette: [0.5, 0.1]\n")
    out = tmp_path / "ds"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "satpose",
            "render",
            str(out),
            "--train",
            "2",
            "--appearance",
            str(bad),
        ],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 2
    assert (
        run.stderr.strip().count("\n") == 0
        and "camera.vignette: range min 0.5 > max 0.1" in run.stderr
    )
    assert not out.exists()


# -- camera effects -----------------------------------------------------------------------
def test_vignette_darkens_the_corners_and_jpeg_leaves_artefacts():
    from satpose.render.camera_effects import apply_camera_effects
    from satpose.render.layers import RenderLayers

    w, h = 320, 200
    cam = Camera.speed().scaled(w, h)
    z = np.zeros((0, 0), np.float32)
    lay = RenderLayers((w, h), None, 0.5, 1, None, None, z, z, z)
    look = replace(SYNTHETIC, noise_var=0.0, stars=False)
    plain = apply_camera_effects(lay, SceneParams(look=look), cam).astype(float)
    dark = apply_camera_effects(lay, SceneParams(look=look, vignette=0.4), cam).astype(float)
    assert plain[h // 2, w // 2] == 128 and abs(dark[h // 2, w // 2] - 128) <= 1
    assert dark[0, 0] == pytest.approx(0.6 * 128, abs=1.5)
    noisy = replace(look, noise_var=0.004)
    raw = apply_camera_effects(lay, SceneParams(look=noisy, seed=1), cam)
    jpg = apply_camera_effects(lay, SceneParams(look=noisy, seed=1, jpeg_quality=30), cam)
    assert np.abs(raw.astype(float) - jpg).mean() > 0.5
    assert jpg.mean() == pytest.approx(raw.mean(), abs=1.0)
    assert jpg.std() < raw.std()  # quantised away: JPEG drops most of the sensor noise


# -- backgrounds --------------------------------------------------------------------------
def test_backgrounds_are_the_sky_alone_and_resume(tmp_path):
    from satpose.render.backgrounds import render_backgrounds

    kw = dict(size=(320, 200), seed=2, appearance="random", progress=False)
    folder = render_backgrounds(tmp_path, 6, **kw)
    index = json.loads((folder / "backgrounds.json").read_text())
    assert [e["filename"] for e in index] == [f"bg{i:06d}.png" for i in range(1, 7)]
    assert {e["background"] for e in index} == {"earth", "black"}
    first = {e["filename"]: (folder / e["filename"]).read_bytes() for e in index}
    img = cv2.imread(str(folder / index[0]["filename"]), cv2.IMREAD_UNCHANGED)
    assert img.shape == (200, 320) and img.dtype == np.uint8
    again = render_backgrounds(tmp_path, 8, **kw)  # more: the first six unchanged
    assert all((again / name).read_bytes() == data for name, data in first.items())
    with pytest.raises(SatposeError, match="other parameters"):
        render_backgrounds(tmp_path, 8, **{**kw, "seed": 3})
    from satpose.render import render_dataset

    render_dataset(tmp_path, n_train=1, n_test=0, size=(320, 200), progress=False)
