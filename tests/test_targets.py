"""Targets as users have them: linear radiance saved through the sRGB curve, an unknown exposure,
masks (files and alpha channels, from the CLI), lossy files refused, and JPEGs fitted by the
lossy route."""

import json
import pathlib
import subprocess
import sys
import tomllib
import warnings

import jax
import numpy as np
import OpenImageIO as oiio
import pytest

import phongfit
from phongfit import internals

ROOT = pathlib.Path(__file__).resolve().parents[1]
DEFAULT = pathlib.Path(phongfit.__file__).parent / "scenes" / "shaded_cylinder.toml"
SHININESS = "objects.cylinder.material.shininess"
DIFFUSE = "lights.0.diffuse"
EXPOSURE = "camera.exposure"


def cylinder(size: int = 48, **camera) -> dict:
    data = tomllib.loads(DEFAULT.read_text())
    data["camera"].update(width=size, height=size, **camera)
    return data


def render(scene, values: dict) -> np.ndarray:
    _, render_fn = phongfit.parametrize(scene, list(values))
    return np.asarray(render_fn({k: np.asarray(v, np.float32) for k, v in values.items()}))


def srgb_encoded(linear: np.ndarray) -> np.ndarray:
    """Linear values through the sRGB curve, as a camera or a physically based renderer saves them."""
    knee = np.maximum(linear, 0.0031308)
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * knee ** (1 / 2.4) - 0.055)


def write_png(path: pathlib.Path, image: np.ndarray, colour_space: str | None = None) -> pathlib.Path:
    """An 8-bit PNG of `image`, tagged as OpenImageIO tags it for `colour_space` (sRGB: an sRGB chunk)."""
    pixels = np.round(255 * np.clip(image, 0, 1)).astype(np.uint8)
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], oiio.UINT8)
    spec.attribute("oiio:ColorSpace", colour_space or "Raw")
    assert out.open(str(path), spec) and out.write_image(pixels) and out.close()
    return path


def run_cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "phongfit", *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600
    )


# -- sRGB ----------------------------------------------------------------------------------------


def test_an_srgb_target_is_fitted_after_decoding_and_its_tag_is_reported_when_read_as_linear(tmp_path):
    scene = phongfit.load_scene(cylinder())
    truth = {DIFFUSE: [0.7, 0.5, 0.3], SHININESS: 30.0}
    linear = render(scene, truth)
    target = write_png(tmp_path / "camera.png", np.dstack([srgb_encoded(linear[..., :3]), linear[..., 3:]]), "sRGB")
    free = list(truth)

    decoded = phongfit.fit(scene, target, free, encoding="srgb", starts=1)
    assert decoded.converged and decoded.eight_bit and decoded.encoding == "srgb"
    for path, value in truth.items():
        z = (decoded.values[path] - np.asarray(value)) / decoded.stderr[path]
        assert np.all(np.abs(z) < 3), (path, decoded.values[path], decoded.stderr[path])

    with pytest.warns(
        phongfit.TargetEncodingWarning, match=r"camera\.png: its metadata declares srgb values; read as linear"
    ):
        as_stored = phongfit.fit(scene, target, free, starts=1)
    z = np.abs(as_stored.values[DIFFUSE] - np.asarray(truth[DIFFUSE])) / as_stored.stderr[DIFFUSE]
    assert np.all(z > 10), z  # the gamma curve, fitted as lighting


def test_a_declared_encoding_other_than_the_one_asked_for_is_said(tmp_path):
    from phongfit import internals

    scene = phongfit.load_scene(cylinder(size=8))
    image = np.random.default_rng(0).uniform(0, 1, (8, 8, 3)).astype(np.float32)
    ours = phongfit.write_image(tmp_path / "ours.png", image)
    tagged = {space: write_png(tmp_path / f"{space}.png", image, space) for space in ("sRGB", "Linear")}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for target, encoding in (
            (ours, "linear"),
            (ours, "srgb"),
            (tagged["sRGB"], "srgb"),
            (tagged["Linear"], "linear"),
        ):
            internals.load_target(target, scene, encoding)
    with pytest.warns(
        phongfit.TargetEncodingWarning, match=r"Linear\.png: its metadata declares linear values; read as srgb"
    ):
        internals.load_target(tagged["Linear"], scene, "srgb")


def test_the_8_bit_rounding_of_an_srgb_target_is_its_encoded_step_decoded():
    from phongfit._fit import FitOptions
    from phongfit.internals import QUANTUM, make_setup

    scene = phongfit.load_scene(cylinder(size=24))
    image = np.round(255 * srgb_encoded(render(scene, {SHININESS: 30.0}))).astype(np.uint8)
    setups = {e: make_setup([scene], [image], [None], [SHININESS], FitOptions(encoding=e)) for e in ("linear", "srgb")}
    held = setups["srgb"].rounding.held[0].ravel().astype(np.float64)
    step = setups["srgb"].rounding.step
    # a step of 1/255 in the file moves the decoded value by the curve's slope there
    up = np.minimum(held + QUANTUM, 1.0)
    decoded = lambda e: np.where(e <= 0.04045, e / 12.92, ((np.maximum(e, 0.04045) + 0.055) / 1.055) ** 2.4)
    inside = up < 1.0
    assert np.allclose(step[inside], (decoded(up) - decoded(held))[inside], rtol=0.05)
    assert np.all(setups["linear"].rounding.step == QUANTUM)


# -- exposure ------------------------------------------------------------------------------------


def test_exposure_scales_the_image_and_round_trips_through_the_scene_file(tmp_path):
    base = cylinder(size=16)
    scene = phongfit.load_scene(base)
    half = phongfit.load_scene(cylinder(size=16, exposure=0.5))
    plain, dimmed = phongfit.render(scene), phongfit.render(half)
    assert np.allclose(dimmed[..., :3], 0.5 * plain[..., :3]) and np.array_equal(dimmed[..., 3], plain[..., 3])

    _, render_fn = phongfit.parametrize(scene, [EXPOSURE])
    slope = jax.grad(lambda e: render_fn({EXPOSURE: e})[..., :3].sum())(np.float32(0.5))
    assert np.isclose(slope, plain[..., :3].sum(), rtol=1e-5)

    assert "exposure" not in (phongfit.save_scene(scene, tmp_path / "one.toml")).read_text()
    written = phongfit.save_scene(half, tmp_path / "half.toml")
    assert tomllib.loads(written.read_text())["camera"]["exposure"] == 0.5
    assert phongfit.load_scene(written).camera.exposure == 0.5
    with pytest.raises(phongfit.SceneError, match=r"camera\.exposure"):
        phongfit.load_scene(cylinder(size=16, exposure=-1.0))


def test_exposure_alone_is_recovered():
    scene = phongfit.load_scene(cylinder())
    result = phongfit.fit(scene, render(scene, {EXPOSURE: 0.6}), [EXPOSURE])
    assert result.converged and abs(float(result.values[EXPOSURE]) - 0.6) < 1e-4
    assert result.scene.camera.exposure == pytest.approx(0.6, abs=1e-4)


def test_a_light_colour_and_the_exposure_are_reported_as_their_product():
    data = cylinder()
    data["light_model"] = {"ambient": [0.0, 0.0, 0.0, 1.0]}
    data["lights"][0].update(ambient=[0.0, 0.0, 0.0, 1.0], specular=[0.0, 0.0, 0.0, 1.0])
    scene = phongfit.load_scene(data)
    truth = {DIFFUSE: [0.8, 0.6, 0.5], EXPOSURE: 0.7}
    target = np.round(255 * render(scene, truth)).astype(np.uint8)
    result = phongfit.fit(scene, target, list(truth))
    words = [e for e in result.entangled if "appear only as a product" in e]
    assert len(words) == 1 and DIFFUSE in words[0] and EXPOSURE in words[0], result.entangled
    product = np.asarray(result.values[DIFFUSE]) * result.values[EXPOSURE]
    assert np.allclose(product, np.multiply(*truth.values()), atol=5e-3), product
    # every component moves with the product, the red object's dim green and blue too: none is held
    assert np.all(np.isinf(result.stderr[DIFFUSE])) and np.isinf(result.stderr[EXPOSURE])
    assert not result.limits and result.psnr > 45


# -- masks, from the command line ----------------------------------------------------------------


@pytest.fixture(scope="module")
def masked_views(tmp_path_factory):
    """A 48x48 cylinder, and two targets of it at shininess 25 whose other half is spoiled: the
    first with a mask file for its good half, the second with alpha 0 on its spoiled half and an
    sRGB tag."""
    folder = tmp_path_factory.mktemp("masks")
    data = cylinder()
    (folder / "scene.json").write_text(json.dumps(data))
    image = render(phongfit.load_scene(data), {SHININESS: 25.0})
    left = np.zeros((48, 48), bool)
    left[:, :24] = True
    first = image.copy()
    first[~left, :3] = 1.0
    phongfit.write_image(folder / "first.png", first)
    phongfit.write_image(folder / "left.png", np.dstack([left] * 3).astype(np.float32))
    second = image.copy()
    second[:24, :3], second[:24, 3] = 0.0, 0.0
    write_png(folder / "second.png", second, "sRGB")
    return folder


def test_cli_masks_from_a_file_and_from_alpha_one_per_target(masked_views):
    folder = masked_views
    done = run_cli(
        "fit", "scene.json", "--target", "first.png", "--mask", "left.png",
        "--scene", "scene.json", "--target", "second.png", "--mask", "alpha",
        "--free", SHININESS, "--starts", "1", "--report", "report.json",
        cwd=folder,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stderr.strip() == (
        "phongfit fit: warning: second.png: its metadata declares srgb values; read as linear, the target "
        "encoding asked for"
    )
    report = json.loads((folder / "report.json").read_text())
    value, error = report["values"][SHININESS], report["stderr"][SHININESS]
    assert abs(value - 25.0) < max(3 * error, 1e-3), (value, error)


@pytest.mark.parametrize(
    "case",
    ["missing", "not an image", "wrong size", "alpha without alpha", "one mask for two targets", "jpeg target"],
)
def test_cli_refuses_bad_masks_and_lossy_targets_before_any_work(masked_views, case, tmp_path):
    folder = masked_views
    (tmp_path / "notes.png").write_text("not an image")
    phongfit.write_image(tmp_path / "small.png", np.ones((8, 8, 3), np.float32))
    phongfit.write_image(tmp_path / "opaque.exr", phongfit.read_image(folder / "first.png")[..., :3])
    jpeg = oiio.ImageOutput.create(str(tmp_path / "photo.jpg"))
    assert jpeg.open(str(tmp_path / "photo.jpg"), oiio.ImageSpec(48, 48, 3, oiio.UINT8))
    assert jpeg.write_image(np.full((48, 48, 3), 128, np.uint8)) and jpeg.close()
    target, masks, named = {
        "missing": ("first.png", [tmp_path / "nowhere.png"], "nowhere.png"),
        "not an image": ("first.png", [tmp_path / "notes.png"], "notes.png"),
        "wrong size": ("first.png", [tmp_path / "small.png"], "8x8; its target first.png is 48x48"),
        "alpha without alpha": (tmp_path / "opaque.exr", ["alpha"], "opaque.exr has no alpha channel"),
        "one mask for two targets": ("first.png", ["alpha", "alpha"], "2 masks for 1 targets"),
        "jpeg target": (tmp_path / "photo.jpg", [], "photo.jpg: JPEG is lossy"),
    }[case]
    mask_flags = [flag for mask in masks for flag in ("--mask", mask)]
    done = run_cli(
        "fit", "scene.json", "--target", target, *mask_flags, "--free", SHININESS, "-o", tmp_path / "out.toml",
        cwd=folder,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "Traceback" not in done.stderr, done.stderr
    assert named in done.stderr and done.stdout == "" and not (tmp_path / "out.toml").exists()
    if case == "jpeg target":  # the line names the route that takes it
        assert "phongfit fit --lossy" in done.stderr, done.stderr


def test_the_api_refuses_a_jpeg_target_naming_it(tmp_path):
    scene = phongfit.load_scene(cylinder(size=16))
    path = tmp_path / "photo.jpeg"
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(16, 16, 3, oiio.UINT8))
    assert out.write_image(np.full((16, 16, 3), 128, np.uint8)) and out.close()
    with pytest.raises(ValueError, match=r"photo\.jpeg: JPEG is lossy"):
        phongfit.fit(scene, path, [SHININESS])
    with pytest.raises(ValueError, match=r"photo\.jpeg: JPEG is lossy"):
        phongfit.explain(scene, path)
    webp = tmp_path / "photo.webp"
    out = oiio.ImageOutput.create(str(webp))
    assert out.open(str(webp), oiio.ImageSpec(16, 16, 3, oiio.UINT8))
    assert out.write_image(np.full((16, 16, 3), 128, np.uint8)) and out.close()
    with pytest.raises(phongfit.SceneError, match=r"photo\.webp: WebP is lossy.*lossy=True takes only JPEGs"):
        phongfit.fit(scene, webp, [SHININESS], lossy=True)


# -- JPEGs, by the lossy route -------------------------------------------------------------------

JPEG_TRUTH = {EXPOSURE: 0.7, SHININESS: 20.0}


def write_jpeg(path: pathlib.Path, image: np.ndarray, quality: int) -> np.ndarray:
    """`image` saved as a JPEG of `quality` by OpenImageIO (libjpeg's tables, 4:2:0), and its
    pixels as decoded (uint8)."""
    pixels = np.round(255 * np.clip(image[..., :3], 0, 1)).astype(np.uint8)
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], 3, oiio.UINT8)
    spec.attribute("compression", f"jpeg:{quality}")
    assert out.open(str(path), spec) and out.write_image(pixels) and out.close()
    return phongfit.read_image(path)


@pytest.fixture(scope="module")
def jpegs(tmp_path_factory):
    """The 48x48 cylinder at JPEG_TRUTH, its scene file, and its JPEGs at quality 75 and 95."""
    folder = tmp_path_factory.mktemp("jpegs")
    data = cylinder()
    (folder / "scene.json").write_text(json.dumps(data))
    image = render(phongfit.load_scene(data), JPEG_TRUTH)
    for quality in (75, 95):
        write_jpeg(folder / f"q{quality}.jpg", image, quality)
    return folder


@pytest.mark.parametrize("quality", [75, 95])
def test_a_jpeg_fitted_by_the_lossy_route_covers_the_truth(jpegs, quality):
    scene = phongfit.load_scene(jpegs / "scene.json")
    result = phongfit.fit(scene, jpegs / f"q{quality}.jpg", list(JPEG_TRUTH), lossy=True)
    assert result.converged and result.lossy and not result.eight_bit
    for path, value in JPEG_TRUTH.items():
        z = (result.values[path] - value) / result.stderr[path]
        assert abs(z) < 3, (path, result.values[path], result.stderr[path])
    assert "JPEG target: errors include its compression" in result.report()
    assert result.to_dict()["lossy"] is True


def test_an_array_decoded_from_a_jpeg_is_fitted_by_the_lossy_route_as_its_file(jpegs):
    scene = phongfit.load_scene(jpegs / "scene.json")
    decoded = np.round(255 * phongfit.read_image(jpegs / "q75.jpg")).astype(np.uint8)
    # libjpeg's quality, and the subsampling, estimated from the pixels: the file's own tables
    estimated, read = internals.estimated_compression(decoded / 255.0), internals.compression_of(jpegs / "q75.jpg")
    assert estimated == read
    by_file = phongfit.fit(scene, jpegs / "q75.jpg", list(JPEG_TRUTH), lossy=True)
    by_array = phongfit.fit(scene, decoded, list(JPEG_TRUTH), lossy=True)
    assert by_array.lossy and not by_array.eight_bit
    for path in JPEG_TRUTH:
        assert by_array.values[path] == pytest.approx(by_file.values[path], rel=1e-6)
        assert by_array.stderr[path] == pytest.approx(by_file.stderr[path], rel=1e-6)


def test_the_cli_fits_a_jpeg_with_lossy_and_its_report_says_so(jpegs, capsys):
    folder = jpegs
    report = folder / "report.json"
    fit = ["fit", str(folder / "scene.json"), "--target", str(folder / "q75.jpg"), "--free", *JPEG_TRUTH]
    assert internals.main([*fit, "--lossy", "--report", str(report), "--force"]) == 0, capsys.readouterr().err
    said = json.loads(report.read_text())
    assert said["lossy"] is True
    for path, value in JPEG_TRUTH.items():
        assert abs(said["values"][path] - value) < 3 * said["stderr"][path], (path, said["values"], said["stderr"])


def test_an_8_bit_target_with_jpeg_blocks_warns_naming_the_route(jpegs, tmp_path):
    scene = phongfit.load_scene(jpegs / "scene.json")
    decoded = np.round(255 * phongfit.read_image(jpegs / "q75.jpg")).astype(np.uint8)
    blocks = r"the target array shows JPEG's 8x8 block structure.*fit it with lossy=True"
    with pytest.warns(phongfit.LossyTargetWarning, match=blocks):
        internals.load_target(decoded, scene)
    png = phongfit.write_image(tmp_path / "decoded.png", decoded / 255.0)
    with pytest.warns(phongfit.LossyTargetWarning, match=r"decoded\.png shows JPEG's 8x8 block structure"):
        internals.load_target(png, scene)
    clean = np.round(255 * render(scene, JPEG_TRUTH)).astype(np.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        internals.load_target(clean, scene)
        internals.load_target(jpegs / "q75.jpg", scene, lossy=True)
