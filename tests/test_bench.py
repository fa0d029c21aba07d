"""`phongfit bench --quick`: it runs, writes the JSON it promises, and its NumPy reference is the
same equation as phongfit's evaluator (so that its ratios compare the same work)."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from phongfit.internals import main
from phongfit.tools import bench as _bench, bench_fit as _bench_fit


def test_numpy_reference_is_phongfits_equation():
    position, normal = _bench.points(500, seed=3)
    lights = _bench.point_lights(3, seed=4)
    ours = np.asarray(_bench.phongfit_shader(lights)(jnp.asarray(position), jnp.asarray(normal)))
    theirs = _bench.numpy_shade(position, normal, lights)
    assert 0.05 < ours[:, :3].mean() < 0.95, "lit, not clamped to black or white"
    assert np.max(np.abs(theirs - ours)) < 1e-5
    lights[1]["linear_attenuation"] = 0.5
    assert np.max(np.abs(_bench.numpy_shade(position, normal, lights) - ours)) > 1e-3


def test_exponent_of_a_power_law():
    x = np.array([1e3, 1e4, 1e5])
    assert _bench.exponent(x, 3e-7 * x**0.9) == pytest.approx(0.9)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """The quick bench's JSON, run with the command's compilation cache in a folder of its own
    (`bench_cache`), which it must leave empty: its compile times are compilations."""
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("PHONGFIT_CACHE_DIR", str(tmp_path_factory.mktemp("bench_cache")))
        assert main(["bench", "--quick", "--json", str(out)]) == 0
    return out


@pytest.mark.mesa  # the quick bench compares with Mesa's GL where it is installed
@pytest.mark.slow
def test_the_bench_compiles_rather_than_loads_from_the_cache(quick, tmp_path_factory):
    folder = tmp_path_factory.getbasetemp() / "bench_cache0"
    assert folder.is_dir() and not list(folder.iterdir())


@pytest.mark.mesa  # the quick bench compares with Mesa's GL where it is installed
@pytest.mark.slow
def test_quick_bench_writes_its_json(quick, capsys):
    results = json.loads(quick.read_text())
    assert {r["V"] for r in results["forward"]} == {1000, 10000}
    for row in results["forward"]:
        assert row["phongfit_vertex_lights_per_s"] > 0 and row["vs_numpy"] > 0
        assert row["numpy_max_diff"] < 1e-5
        assert row.get("gl_max_diff", 0.0) < 1e-3 or "skipped" in row["gl"]
    d = results["derivatives"][0]
    assert d["P"] == 4 and d["jvp_vs_forward"] > 0 and d["vjp_vs_forward"] > 0
    assert [r["size"] for r in results["images"]] == [32, 64]
    (big,) = results["big_mesh"]
    assert big["V"] == big["pixels"] == 32 * 32 and big["image_vs_lighting"] > 0
    assert big["render_fn_forward_vs_lighting"] > 0 and "render_fn_vjp_vs_lighting" not in big
    assert big.get("gl_max_diff_8bit", 0) <= 1 or "skipped" in big["gl"]  # the same image as GL's
    assert all(r["prepare_s"] > 0 and r["evaluate_s"] > 0 for r in results["images"])
    assert set(results["exponents"]) == {"time_vs_vertex_lights", "evaluation_vs_pixels", "gather_vs_pixels"}
    assert all(isinstance(t["met"], bool) for t in results["targets"])
    assert results["fit"].startswith("skipped")


@pytest.mark.mesa  # the quick bench compares with Mesa's GL where it is installed
@pytest.mark.slow
def test_bench_refuses_to_replace_json(quick, capsys):
    assert main(["bench", "--quick", "--json", str(quick)]) == 2
    assert "exists" in capsys.readouterr().err


def test_the_fit_row_measures_the_default_fit_beside_one_start_and_scipy():
    row = _bench_fit.fitting(64)
    assert row["default_starts"] > 1 and row["default_s"] > 0 and row["run_s"] > 0
    assert row["default_vs_single"] == row["default_s"] / row["run_s"]
    assert row["default_error"] < 1e-3 and row["error"] < 1e-3
    assert "vs_scipy" in row or row["scipy"].startswith("skipped")
