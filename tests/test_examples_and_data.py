"""The example reproduces the lecture's program; the synthetic targets are what their script
makes (bit for bit on one machine; to float32 rounding, or one 8-bit step, on another)."""

import importlib.util
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import phongfit

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_shaded_cylinder_example_renders_the_built_in_scene(tmp_path):
    out = tmp_path / "cyl.png"
    result = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "shaded_cylinder.py"), str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    expected = np.round(255 * phongfit.render(phongfit.default_scene()))
    assert np.array_equal(np.round(255 * phongfit.read_image(out)), expected)


def _make(folder: pathlib.Path, script: str) -> None:
    """data_synthetic/`script`, writing its targets into `folder`."""
    command = [sys.executable, str(ROOT / "data_synthetic" / script), str(folder)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.slow
def test_synthetic_targets_are_reproduced_by_their_script(tmp_path):
    _make(tmp_path, "make_targets.py")
    shipped = ROOT / "data_synthetic"
    manifest = json.loads((shipped / "shaded_cylinder" / "manifest.json").read_text())
    assert json.loads((tmp_path / "shaded_cylinder" / "manifest.json").read_text()) == manifest
    made = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.suffix in (".exr", ".png"))
    ours = [p.relative_to(shipped) for p in shipped.rglob("*") if p.suffix in (".exr", ".png")]
    assert made == sorted(p for p in ours if p.parts[0] != "foreign")  # foreign/: make_foreign.py's
    problems = [phongfit.load_problem(p) for p in (ROOT / "fitting").glob("*.toml")]
    views = sum(target is None for problem in problems for _, target in problem.views)
    assert len(made) == 2 * len(manifest["targets"]) + 3 * views
    # The shipped files were made on another machine: a float32 render there and here may round
    # differently (summation order, FMA), and a PNG's 8-bit value may then flip by one step. This
    # machine's float32 renders of these targets are within 1.6e-6 of float64 ones; 1e-5 leaves
    # room for two such renders and is still far below what a changed target moves (over 1e-3).
    for name in made:
        ours, theirs = phongfit.read_image(tmp_path / name), phongfit.read_image(shipped / name)
        assert np.abs(ours - theirs).max() <= (1 / 255 if name.suffix == ".png" else 1e-5), name
    base, moved = (phongfit.read_image(shipped / "shaded_cylinder" / f"{n}.exr") for n in ("base", "light_moved"))
    assert np.abs(base - moved).max() > 0.1


@pytest.mark.skipif(importlib.util.find_spec("mitsuba") is None, reason="needs Mitsuba 3 (pip install mitsuba drjit)")
def test_foreign_target_is_reproduced_by_its_script(tmp_path):
    _make(tmp_path, "make_foreign.py")
    name = pathlib.Path("foreign", "lambert_sphere_mitsuba.exr")
    ours, theirs = phongfit.read_image(tmp_path / name), phongfit.read_image(ROOT / "data_synthetic" / name)
    # bit for bit on the machine that made it (1024 samples a pixel, seed 0); another CPU's vector
    # width may round the last bits differently, far below its Monte Carlo noise (1e-4)
    assert np.abs(ours - theirs).max() <= 1e-4


@pytest.mark.slow
def test_explain_and_sensitivity_example_runs_on_a_small_image(tmp_path):
    result = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "explain_and_sensitivity.py"), "--size", "24", "-o", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    assert "GL_SHININESS" in result.stdout.split("runners-up")[0]
    assert {p.name for p in tmp_path.iterdir()} == {"target.png", "sensitivity.png", "sensitivity.json"}
