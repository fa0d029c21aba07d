"""Fits whose truths sit on GL's bounds (a colour or an attenuation at 0, a shininess or a spot
exponent at 0 or 128, a mix of bound and interior values), from phongfit's float render and from
Mesa's 8-bit render: each converges, holds the value exactly at its bound, and reports a one-sided
confidence limit instead of a ±; the CLI writes its outputs and exits 0."""

import copy
import json
import os
import pathlib
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import gl_reference as gl  # noqa: E402
from helpers import BOUNDS_SPHERE as SPHERE  # noqa: E402

import phongfit  # noqa: E402
from phongfit import internals  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
M, L = "objects.s.material.", "lights.0."

# name: (truth's changes to SPHERE, the start's, the free paths)
CASES = {
    "specular at 0": ({M + "specular": [0, 0, 0, 1]}, {M + "specular": [0.3, 0.3, 0.3, 1]}, [M + "specular"]),
    "emission at 0": ({}, {M + "emission": [0.1, 0.1, 0.1, 1]}, [M + "emission"]),
    "one diffuse channel at 0": (
        {M + "diffuse": [0.5, 0, 0.2, 1]},
        {M + "diffuse": [0.4, 0.2, 0.3, 1]},
        [M + "diffuse"],
    ),
    "linear attenuation at 0": (
        {L + "constant_attenuation": 0.5},
        {L + "constant_attenuation": 0.5, L + "linear_attenuation": 0.05},
        [L + "linear_attenuation"],
    ),
    "shininess at 0": ({M + "shininess": 0.0}, {M + "shininess": 5.0}, [M + "shininess"]),
    "shininess at 128": ({M + "shininess": 128.0}, {M + "shininess": 60.0}, [M + "shininess"]),
    "spot exponent at 128": (
        {L + "spot_cutoff": 30.0, L + "spot_exponent": 128.0},
        {L + "spot_cutoff": 30.0, L + "spot_exponent": 60.0},
        [L + "spot_exponent"],
    ),
    "ambient at 0 with the light's position": (
        {M + "ambient": [0, 0, 0, 1]},
        {M + "ambient": [0.2, 0.2, 0.2, 1], L + "position": [3.5, 3.5, 9, 1]},
        [L + "position", M + "ambient"],
    ),
}


def _scene(changes: dict) -> phongfit.Scene:
    data = copy.deepcopy(SPHERE)
    for path, value in changes.items():
        head, index, *rest = path.split(".")
        owner = data["lights"][0] if head == "lights" else data["objects"][0][rest[0]]
        owner[rest[-1]] = value
    return phongfit.load_scene(data)


def _target(scene, kind: str) -> np.ndarray:
    if kind == "float":
        return np.asarray(phongfit.render(scene))
    if not gl.AVAILABLE:
        pytest.skip(gl.REASON or "OSMesa unavailable")
    return gl.gl_render_uint8(scene)


def _truth(truth: dict, path: str) -> np.ndarray:
    return np.asarray(phongfit.parametrize(_scene(truth), [path])[0][path], dtype=np.float64)


@pytest.mark.parametrize("kind", ["float", pytest.param("mesa 8-bit", marks=pytest.mark.mesa)])
@pytest.mark.parametrize("case", list(CASES))
def test_a_value_on_its_bound_converges_there_with_a_one_sided_limit(case, kind):
    truth, start, free = CASES[case]
    result = phongfit.fit(_scene(start), _target(_scene(truth), kind), free)
    print(f"\n{case}, {kind}:\n{result.report()}")
    assert result.converged and result.trusted and not result.outliers.regions, result.report()  # in-model: no outliers
    held = 0
    for path in free:
        value, expected = np.asarray(result.values[path]), _truth(truth, path)
        p = internals.resolve(_scene(start), path)
        low, high = p.transform.bounds if p.transform.bounds else (-np.inf, np.inf)
        on_bound = (expected == low) | (expected == high)
        limit = result.limits.get(path, np.full(np.shape(value), np.nan))
        at = ~np.isnan(limit)
        held += int(np.sum(at))
        assert np.all(at == on_bound), (path, limit)  # held exactly where the truth is on a bound
        assert np.all(value[at] == expected[at]) and np.all(np.isnan(np.asarray(result.stderr[path])[at]))
        assert np.all((limit[at] > low) if np.all(expected[at] == low) else (limit[at] < high))
        interior = np.asarray(result.stderr[path])[~at]
        assert np.all(np.abs(value[~at] - expected[~at]) <= np.maximum(3 * interior, 1e-4)), path
    assert held and "at the bound:" in result.report()
    json.dumps(result.to_dict())  # the limits serialise


def test_an_interior_value_near_a_bound_is_not_held():
    truth, start, free = {M + "specular": [0.05, 0.3, 0.3, 1]}, {M + "specular": [0.3, 0.3, 0.3, 1]}, [M + "specular"]
    result = phongfit.fit(_scene(start), _target(_scene(truth), "float"), free)
    assert result.converged and not result.limits, result.report()
    np.testing.assert_allclose(result.values[M + "specular"], [0.05, 0.3, 0.3], rtol=1e-4)


def test_the_cli_fit_of_a_value_on_its_bound_writes_its_outputs_and_exits_0(tmp_path):
    truth, start, free = CASES["specular at 0"]
    scene_file, target_file = tmp_path / "start.toml", tmp_path / "target.exr"
    phongfit.save_scene(_scene(start), scene_file)
    phongfit.write_image(target_file, phongfit.render(_scene(truth)))
    report = tmp_path / "report.json"
    argv = ["fit", str(scene_file), "--target", str(target_file), "--free", *free]
    code = internals.main([*argv, "-o", str(tmp_path / "fitted.toml"), "--report", str(report)])
    assert code == 0 and (tmp_path / "fitted.toml").is_file()
    assert json.loads(report.read_text())["limits"][free[0]] is not None


def test_a_spot_cutoff_whose_cone_reaches_past_every_point_is_reported_at_90_with_its_lower_limit():
    """(Its floor is lit per pixel: the cutoff's steps are the pixels' cone angles.) The steps the
    report counts are those of the progress lines and of the history, one cost a step."""
    data = phongfit.scene_to_dict(phongfit.load_scene(ROOT / "fitting" / "scenes" / "lamp_over_floor.toml"))
    data["lights"][0] |= {"spot_direction": [0.0, 0.0, -1.0], "spot_cutoff": 90.0}
    target = phongfit.render(phongfit.load_scene(data))
    data["lights"][0]["spot_cutoff"] = 60.0
    steps = []
    result = phongfit.fit(
        phongfit.load_scene(data), target, ["lights.0.spot_cutoff"], verbose=lambda *s: steps.append(s), history=True
    )
    print("\n" + result.report())
    assert [n for n, _ in steps] == list(range(1, result.num_steps + 1)) and result.num_steps > 0
    assert [c for _, c in steps] == result.history and f"in {result.num_steps} steps" in result.report()
    low, high = result.intervals["lights.0.spot_cutoff"]
    assert result.converged and high == 90.0 and 60.0 < low < 90.0
    assert result.values["lights.0.spot_cutoff"] == 90.0 and np.isnan(result.stderr["lights.0.spot_cutoff"])
    assert result.limits["lights.0.spot_cutoff"] == low and "≥" in result.report()
    assert float(result.scene.lights[0].spot_cutoff) == 90.0


@pytest.mark.parametrize("shininess", [0.0, 5.0])
def test_a_shininess_of_0_under_an_attenuated_light_is_found_though_the_image_jumps_there(shininess):
    """At exactly 0, GL's specular term under a light it attenuates is (n·L)^(n·L), not the limit
    of s → 0+ (1 wherever n·h > 0): no solve reaches 0 from above (it stopped at 0.52 ± 0.03 on
    a sphere's 8-bit render). The fit tries 0 itself and keeps it where the cost is lower; a
    shininess of 5 is fitted as before."""
    attenuated = {L + "linear_attenuation": 0.2}
    truth, start = {**attenuated, M + "shininess": shininess}, {**attenuated, M + "shininess": 10.0}
    target = np.round(255 * np.clip(np.asarray(phongfit.render(_scene(truth)))[..., :3], 0, 1)).astype(np.uint8)
    result = phongfit.fit(_scene(start), target, [M + "shininess"])
    value, stderr = float(result.values[M + "shininess"]), float(result.stderr[M + "shininess"])
    print(f"\ntruth {shininess}: {value} ± {stderr}\n{result.report()}")
    assert result.converged and not result.limits
    if shininess == 0:
        assert value == 0.0 and np.isnan(stderr)
        assert f"{M}shininess is GL's 0, held at the bound" in result.report()
        assert float(result.scene.objects[0].material.shininess) == 0.0
    else:
        assert abs(value - shininess) <= 3 * stderr and "GL's 0" not in result.report()
