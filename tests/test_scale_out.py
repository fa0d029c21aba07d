"""Batched fits (`fit_many`) give what one `fit` per target gives, and splitting the fits, or one
fit's pixels, among devices changes nothing but the rounding."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import phongfit

ROOT = pathlib.Path(__file__).resolve().parents[1]

FLOOR = {
    "camera": {"eye": [0.0, -8.0, 8.0], "center": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0], "width": 24, "height": 24},
    "light_model": {"ambient": [0.0, 0.0, 0.0, 1.0]},
    "lights": [{"index": 0, "frame": "world", "position": [1.0, 1.0, 2.5, 1.0], "specular": [0.0, 0.0, 0.0, 1.0]}],
    "objects": [
        {
            "name": "floor",
            "mesh": {"primitive": "plane", "size": [8.0, 8.0]},
            "lighting": "pixel",
            "material": {"ambient_and_diffuse": [0.7, 0.7, 0.7, 1.0]},
        }
    ],
}
FREE = ["lights.0.position"]
TRUTHS = [[0.5 * k - 0.9, 0.8, 2.0 + 0.1 * k] for k in range(5)]


def targets(scene):
    _, render_fn = phongfit.parametrize(scene, FREE)
    return [np.asarray(render_fn({FREE[0]: np.asarray(t, np.float32)})) for t in TRUTHS]


def eight_bit_without_a_pixel(image):
    """The target in 8 bits, and a mask of all but one pixel: a pixel count that 4 devices do not
    divide, so that the split fit pads its residuals."""
    mask = np.ones(image.shape[:2], bool)
    mask[12, 12] = False
    return (np.clip(image[..., :3], 0, 1) * 255).round().astype(np.uint8), mask


@pytest.fixture(scope="module")
def unsplit():
    """`fit_many` over all targets, and `fit` on each alone (one compilation each)."""
    scene = phongfit.load_scene(FLOOR)
    images = targets(scene)
    return phongfit.fit_many(scene, images, FREE, starts=2), [phongfit.fit(scene, i, FREE, starts=2) for i in images]


@pytest.mark.slow
def test_fit_many_gives_each_target_its_own_fit(unsplit):
    many, alone = unsplit
    assert len(many) == len(TRUTHS)
    for result, single, truth in zip(many, alone, TRUTHS):
        assert result.converged and single.converged
        np.testing.assert_allclose(result.values[FREE[0]], truth, rtol=1e-3)
        np.testing.assert_allclose(result.values[FREE[0]], single.values[FREE[0]], rtol=1e-5)
        np.testing.assert_allclose(result.stderr[FREE[0]], single.stderr[FREE[0]], rtol=1e-2, atol=1e-6)
        # not the same step count: the batched program may round differently, and a rounding
        # can end a solve a step sooner or later (the values agree all the same, as above)
        assert 0 < result.num_steps <= 100 and 0 < single.num_steps <= 100
        assert result.saturated == single.saturated


def test_fit_many_refuses_scenes_of_different_structure():
    one = phongfit.load_scene(FLOOR)
    other = phongfit.load_scene({**FLOOR, "camera": {**FLOOR["camera"], "width": 20}})
    images = targets(one)[:1] + [np.zeros((24, 20, 3), np.float32)]
    with pytest.raises(phongfit.ArgumentError, match="differ in structure"):
        phongfit.fit_many([one, other], images, FREE)


@pytest.mark.parametrize("path", ["lights.0.spot_cutoff", "lights.0.spot_direction"])
def test_fit_many_refuses_what_only_fit_searches(path):
    spot = phongfit.load_scene(ROOT / "fitting" / "scenes" / "spot_on_sphere.toml")
    with pytest.raises(phongfit.ArgumentError, match=f"{path}.*does not batch; use fit"):
        phongfit.fit_many(spot, [np.zeros((96, 96, 3), np.float32)], [path])


SPLIT = """
import json, sys
import jax, phongfit
sys.path.insert(0, {tests!r})
from test_scale_out import FLOOR, FREE, eight_bit_without_a_pixel, targets
scene = phongfit.load_scene(FLOOR)
images = targets(scene)
many = phongfit.fit_many(scene, images, FREE, starts=2, devices="all")
one = phongfit.fit(scene, images[0], FREE, starts=2, devices="all")
eight, mask = eight_bit_without_a_pixel(images[0])
masked = phongfit.fit(scene, eight, FREE, starts=2, devices="all", mask=mask)
print(json.dumps({{
    "devices": jax.device_count(),
    "many": [[r.values[FREE[0]].tolist(), r.num_steps] for r in many],
    "one": one.values[FREE[0]].tolist(), "stderr": one.stderr[FREE[0]].tolist(),
    "masked": masked.values[FREE[0]].tolist(), "masked_stderr": masked.stderr[FREE[0]].tolist(),
    "masked_residuals": masked.residuals,
}}))
"""


@pytest.mark.slow
def test_splitting_fits_and_pixels_among_four_cpu_devices_gives_the_unsplit_results(unsplit):
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4", "JAX_PLATFORMS": "cpu"}
    code = SPLIT.format(tests=os.path.dirname(__file__))
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["devices"] == 4
    many, alone = unsplit
    assert len(out["many"]) == len(many)  # 5 fits padded to 8 for 4 devices, the padding dropped
    for (values, steps), result in zip(out["many"], many):  # the steps may differ: split sums round differently
        np.testing.assert_allclose(values, result.values[FREE[0]], rtol=1e-5)
        assert 0 < steps <= 100
    np.testing.assert_allclose(out["one"], alone[0].values[FREE[0]], rtol=1e-5)
    np.testing.assert_allclose(out["stderr"], alone[0].stderr[FREE[0]], rtol=1e-2, atol=1e-6)
    scene = phongfit.load_scene(FLOOR)
    eight, mask = eight_bit_without_a_pixel(targets(scene)[0])
    masked = phongfit.fit(scene, eight, FREE, starts=2, mask=mask)
    assert out["masked_residuals"] == masked.residuals and masked.residuals % 12  # padded for 4 devices
    # an 8-bit target: each solve stops once a Gauss–Newton step would move the values by under
    # 1/100 of a standard error, so where the split rounds differently and stops a step apart,
    # the two values are within 2/100 of a standard error (here up to 1.6e-5 relative)
    assert np.all(np.abs(np.subtract(out["masked"], masked.values[FREE[0]])) <= 0.02 * masked.stderr[FREE[0]])
    np.testing.assert_allclose(out["masked_stderr"], masked.stderr[FREE[0]], rtol=1e-2)
