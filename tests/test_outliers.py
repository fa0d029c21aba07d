"""A target with something painted over part of it, fitted without a mask: the fit says where the
pixels that disagree far beyond the noise are, that its answer is not to be trusted (exit status
1, nothing written) and what to do, gives no confidence limit to a value only the outliers hold at
a bound, and the JSON says so; under the Cauchy loss the fit leaves them out and covers the truth.
In-model targets (8-bit, noisy, nothing painted over) are not flagged."""

import copy
import json

import numpy as np
import pytest
from helpers import BOUNDS_SPHERE

import phongfit
from phongfit import internals

FREE = ["lights.0.position", "objects.s.material.specular"]
BOX = (30, 49, 14, 33)  # x0, x1, y0, y1 of the painted square: over the highlight, most of it on the sphere


def _scene(start: bool) -> phongfit.Scene:
    """The sphere as the target shows it, or the fit's start: the light and the specular off."""
    data = copy.deepcopy(BOUNDS_SPHERE)
    if start:
        data["objects"][0]["material"]["specular"] = [0.2, 0.2, 0.2, 1]
        data["lights"][0]["position"] = [3.5, 3.5, 9, 1]
    return phongfit.load_scene(data)


TRUTH = {"lights.0.position": np.array([3.0, 4.0, 10.0]), "objects.s.material.specular": np.full(3, 0.3)}


def _target(seed: int, painted: bool) -> np.ndarray:
    image = np.asarray(phongfit.render(_scene(start=False)))[..., :3]
    image = image + np.random.default_rng(seed).normal(0, 0.01, image.shape)
    if painted:
        x0, x1, y0, y1 = BOX
        image[y0 : y1 + 1, x0 : x1 + 1] = 0.1
    return np.round(np.clip(image, 0, 1) * 255).astype(np.uint8)


def test_an_occluded_target_fitted_without_a_mask_says_where_the_outliers_are_and_is_not_trusted(tmp_path, capsys):
    scene, target = tmp_path / "start.toml", tmp_path / "painted.png"
    phongfit.save_scene(_scene(start=True), scene)
    phongfit.write_image(target, _target(0, painted=True) / 255.0)
    argv = ["fit", str(scene), "--target", str(target), "--free", *FREE, "--report", str(tmp_path / "fit.json")]
    assert internals.main([*argv, "-o", str(tmp_path / "fitted.toml")]) == 1
    out, err = capsys.readouterr()
    print(out)
    assert "not to be trusted: outliers pull it: wrote nothing" in err and not (tmp_path / "fitted.toml").exists()
    assert "converged in" in out and "NOT to be trusted" in out and "--mask" in out and "--loss cauchy" in out
    assert "in 1 region: x 30-49, y 14-33" in out  # the painted square, where it covers the sphere
    assert internals.main([*argv, "--write-unconverged"]) == 1
    written = json.loads((tmp_path / "fit.json").read_text())
    assert written["converged"] is True and written["trusted"] is False
    outliers = written["outliers"]
    ((region,),) = [outliers["regions"]]
    assert region["box"] == list(BOX) and not region["left_out"] and 0.2 < outliers["share"] < 0.3
    # the fit holds specular channels at 0 (truth 0.3) only because the square pulls it: no limit for them
    held = outliers["unsupported"]["objects.s.material.specular"]
    assert held and all(written["limits"]["objects.s.material.specular"][k] is None for k in held)
    assert all(written["values"]["objects.s.material.specular"][k] == 0 for k in held)
    assert "no limit" in out and "at the bound:" not in out


def test_the_cauchy_loss_leaves_the_occluder_out_and_covers_the_truth():
    result = phongfit.fit(_scene(start=True), _target(0, painted=True), FREE, loss="cauchy")
    print(result.report())
    assert result.converged and result.trusted, result.report()
    ((region,),) = [result.outliers.regions]
    assert region.left_out and region.box == BOX and "left out" in result.report()
    for path in FREE:
        z = np.abs(result.values[path] - TRUTH[path]) / result.stderr[path]
        assert np.all(z <= 3), (path, z, result.report())
    assert json.loads(json.dumps(result.to_dict()))["outliers"]["regions"][0]["left_out"] is True


@pytest.mark.parametrize("loss, seeds", [("linear", (1, 2, 3)), ("cauchy", (4,))])
def test_in_model_targets_are_not_flagged(loss, seeds):
    for seed in seeds:
        result = phongfit.fit(_scene(start=True), _target(seed, painted=False), FREE, loss=loss)
        assert result.trusted and not result.outliers.regions, result.report()
        assert "outliers" not in result.report()
