"""Fitting: parametrize's render_fn, bounded values, the fitting problems' expected outcomes,
honest standard errors on noisy 8-bit targets, and the CLI."""

import copy
import json
import pathlib
import subprocess
import sys
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import COUNTED

import phongfit
from phongfit._problems import load_problem

ROOT = pathlib.Path(__file__).resolve().parents[1]
PROBLEMS = sorted((ROOT / "fitting").glob("*.toml"))


def test_render_fn_at_the_start_is_the_scene_render_and_transforms_compose():
    scene = phongfit.default_scene()
    params, render_fn = phongfit.parametrize(scene, ["lights.0.position", "objects.cylinder.material.shininess"])
    assert params["lights.0.position"].tolist() == [50.0, 100.0, 30.0]
    assert np.allclose(jax.jit(render_fn)(params), phongfit.render(scene), atol=1e-6)
    shininess = jnp.array([5.0, 40.0])
    batch = jax.vmap(lambda s: render_fn({**params, "objects.cylinder.material.shininess": s}))(shininess)
    assert batch.shape == (2, 256, 256, 4) and not np.allclose(batch[0], batch[1])
    jacobian = jax.jacfwd(render_fn)(params)
    assert jacobian["lights.0.position"].shape == (256, 256, 4, 3)


def test_tied_ambient_and_diffuse_and_back_material_following_front():
    data = {"light_model": {"two_side": True}, "lights": [{}],
            "objects": [{"mesh": {"primitive": "sphere"}, "back_material": {"diffuse": [0, 1, 0, 1]}}]}
    scene = phongfit.load_scene(data)
    params, render_fn = phongfit.parametrize(scene, ["objects.0.material.ambient_and_diffuse"])
    lighting = render_fn.model.with_params({"objects.0.material.ambient_and_diffuse": jnp.array([0.1, 0.2, 0.3])})
    assert lighting.materials[0].ambient[:3].tolist() == pytest.approx([0.1, 0.2, 0.3])
    assert lighting.materials[0].diffuse[:3].tolist() == pytest.approx([0.1, 0.2, 0.3])
    assert lighting.back_materials[0].ambient[:3].tolist() == pytest.approx([0.1, 0.2, 0.3])  # follows the front
    assert lighting.back_materials[0].diffuse[:3].tolist() == [0.0, 1.0, 0.0]  # set by GL_BACK: kept


@pytest.mark.parametrize("z", [-1e3, -30.0, 0.0, 30.0, 1e3])
def test_reparameterised_values_stay_in_gl_ranges(z):
    scene = phongfit.load_scene({"lights": [{"position": [0, 0, 5, 1], "spot_cutoff": 30.0}],
                                 "objects": [{"mesh": {"primitive": "sphere"}}]})
    paths = ["objects.0.material.shininess", "lights.0.spot_cutoff", "lights.0.spot_exponent",
             "lights.0.linear_attenuation", "objects.0.material.specular", "lights.0.spot_direction"]
    for path in paths:
        p = phongfit._params.resolve(scene, path)
        value = np.asarray(p.transform.decode(jnp.full(p.transform.size, z)))
        assert np.all(np.isfinite(value)), path
        if path.endswith(("shininess", "exponent")):
            assert 0.0 <= value <= 128.0
        elif path.endswith("cutoff"):
            assert 0.0 <= value <= 90.0
        elif path.endswith("direction"):
            assert np.linalg.norm(value) == pytest.approx(1.0, abs=1e-6)
        else:
            assert np.all(value >= 0.0)


@pytest.mark.parametrize("path, message", [
    ("lights.3.position", "no GL_LIGHT3 in the scene"),
    ("lights.0.positon", "did you mean 'position'?"),
    ("objects.cylinder.material.shine", "is not one of"),
    ("objects.teapot.material.shininess", "no object 'teapot'"),
    ("objects.cylinder.back_material.diffuse", None),  # two_side is on in the ShadedCylinder: valid
    ("lights.0.spot_cutoff", "is not a spot"),
])
def test_bad_free_paths_say_what_is_valid(path, message):
    scene = phongfit.default_scene()
    if message is None:
        phongfit._params.resolve(scene, path)
        return
    with pytest.raises(phongfit.SceneError, match=message):
        phongfit._params.resolve(scene, path)


@pytest.mark.parametrize("problem_file", PROBLEMS, ids=[p.stem for p in PROBLEMS])
def test_fitting_problem_noise_free_float_target_meets_its_expected_outcome(problem_file):
    problem = load_problem(problem_file)
    result = problem.solve()
    failures = problem.check(result, rtol=1e-3)
    print(f"\n{problem.name}: {result.num_steps} steps, cost {result.cost:.3g}; {failures or 'met'}")
    assert not failures, result.report()
    for path in problem.free:
        if path in problem.entangled:
            assert np.all(np.isinf(result.stderr[path]))


def test_standard_errors_cover_the_truth_on_noisy_8bit_targets():
    problem = load_problem(ROOT / "fitting" / "highlight_shininess_specular.toml")
    seeds, covered, total = range(40), 0, 0
    for seed in seeds:
        result = problem.solve(eight_bit=True, noise=0.01, seed=seed)
        for path in problem.free:
            z = np.abs(result.values[path] - problem.truth[path]) / result.stderr[path]
            covered += int(np.sum(z <= 3))
            total += z.size
    print(f"\n{COUNTED}noisy 8-bit targets: truth within 3 standard errors for {covered} of {total} values over {len(seeds)} seeds")
    assert covered >= 0.95 * total


@pytest.mark.parametrize("solver", ["gauss-newton", "bfgs"])
def test_searched_values_need_a_trust_region_solver(solver):
    scene = phongfit.load_scene(ROOT / "fitting" / "scenes" / "spot_on_sphere.toml")
    with pytest.raises(phongfit.SceneError, match="lights.0.spot_direction is fitted by a search.*lm or dogleg"):
        phongfit.fit(scene, np.zeros((96, 96, 3), np.float32), ["lights.0.spot_direction"], solver=solver)


def test_spot_axis_with_its_cutoff_held_is_searched_too():
    # the axis moves the cone's edge across vertices even when the cutoff is not free
    data = tomllib.loads((ROOT / "fitting" / "scenes" / "spot_on_sphere.toml").read_text())
    data["lights"][0]["spot_cutoff"] = 12.0
    axis = np.array([0.041854, 0.055806, -0.997564])
    true = copy.deepcopy(data)
    true["lights"][0].update(spot_direction=axis.tolist(), spot_exponent=8.0)
    target = np.asarray(phongfit.render(phongfit.load_scene(true)))
    result = phongfit.fit(phongfit.load_scene(data), target, ["lights.0.spot_direction", "lights.0.spot_exponent"])
    assert np.max(np.abs(result.values["lights.0.spot_direction"] - axis)) < 1e-3
    assert float(result.values["lights.0.spot_exponent"]) == pytest.approx(8.0, rel=1e-3)
    assert result.cost < 1e-6


def test_standard_errors_do_not_depend_on_the_order_of_the_free_paths():
    problem = load_problem(ROOT / "fitting" / "highlight_shininess_specular.toml")
    target = problem.targets(eight_bit=True, noise=0.01, seed=1)
    scene = problem.views[0][0]
    given, reversed_ = (phongfit.fit(scene, target, list(order)) for order in (problem.free, problem.free[::-1]))
    for path in problem.free:
        assert given.values[path] == pytest.approx(reversed_.values[path], rel=1e-4)
        assert given.stderr[path] == pytest.approx(reversed_.stderr[path], rel=1e-3)


def test_8bit_quantisation_alone_is_not_reported_as_exact():
    # A noise-free 8-bit target: the white-noise σ²(JᵀJ)⁻¹ alone would claim far too much.
    problem = load_problem(ROOT / "fitting" / "shaded_cylinder_light.toml")
    result = problem.solve(eight_bit=True, starts=1)
    error = np.abs(result.values["lights.0.position"] - problem.truth["lights.0.position"])
    print(f"\nerror {error}, stderr {result.stderr['lights.0.position']}")
    assert np.all(error <= 3 * result.stderr["lights.0.position"])
    assert result.eight_bit


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "phongfit._cli", *args], cwd=cwd, capture_output=True, text=True, timeout=600)


def test_cli_fit_writes_the_fitted_scene_and_report_and_keeps_inputs(tmp_path):
    target = ROOT / "data_synthetic" / "shaded_cylinder" / "light_moved_shininess_25.exr"
    scene = pathlib.Path(phongfit.__file__).parent / "scenes" / "shaded_cylinder.toml"
    out, report = tmp_path / "fitted.toml", tmp_path / "report.json"
    result = run_cli("fit", str(scene), "--target", str(target), "--free", "lights.0.position",
                     "objects.cylinder.material.shininess", "--starts", "1", "-o", str(out), "--report", str(report),
                     cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    fitted = phongfit.load_scene(out)
    assert fitted.lights[0].position[:3] == pytest.approx([40.0, 80.0, 50.0], rel=1e-3)
    assert float(fitted.objects[0].material.shininess) == pytest.approx(25.0, rel=1e-3)
    assert json.loads(report.read_text())["converged"] is True
    again = run_cli("fit", str(scene), "--target", str(target), "--free", "lights.0.position", "-o", str(target), cwd=tmp_path)
    assert again.returncode == 2 and "is an input" in again.stderr


def test_saved_scene_round_trips(tmp_path):
    scene = phongfit.load_scene(ROOT / "fitting" / "scenes" / "two_spheres_two_lights.toml")
    path = phongfit.save_scene(scene, tmp_path / "copy.toml")
    again = phongfit.load_scene(path)
    assert np.array_equal(phongfit.render(again), phongfit.render(scene))
    assert phongfit.save_scene(again, tmp_path / "copy.json").exists()


@pytest.fixture(scope="module")
def sphere_problem():
    problem = load_problem(ROOT / "fitting" / "highlight_shininess_specular.toml")
    return problem, problem.views[0][0], problem.targets()[0]


@pytest.mark.parametrize("solver", ["dogleg", "gauss-newton"])
def test_other_least_squares_solvers_recover_the_highlight(sphere_problem, solver):
    problem, scene, target = sphere_problem
    result = phongfit.fit(scene, target, list(problem.free), solver=solver, max_steps=300)
    assert not problem.check(result, rtol=1e-3), result.report()


def test_bfgs_on_the_summed_squares_runs_but_is_the_weaker_tool(sphere_problem):
    # BFGS's first, gradient-sized step drives two specular channels to the floor of their
    # range, where it then meets its gradient tolerance: it lowers the cost, but LM is the tool.
    problem, scene, target = sphere_problem
    result = phongfit.fit(scene, target, list(problem.free), solver="bfgs", max_steps=300)
    print(f"\nBFGS: cost {result.start_cost:.4g} -> {result.cost:.4g} in {result.num_steps} steps")
    assert result.cost < result.start_cost / 4


def test_robust_loss_resists_outliers_that_pull_the_linear_fit(sphere_problem):
    problem, scene, target = sphere_problem
    spoiled = target.copy()
    rng = np.random.default_rng(3)
    rows, cols = rng.integers(30, 66, 60), rng.integers(30, 66, 60)
    spoiled[rows, cols, :3] = 1.0  # hot pixels on the sphere
    free = list(problem.free)
    linear = phongfit.fit(scene, spoiled, free)
    errors = {}
    for loss in ("linear", "huber", "cauchy"):
        result = linear if loss == "linear" else phongfit.fit(scene, spoiled, free, loss=loss, loss_scale=0.02)
        errors[loss] = max(float(np.max(np.abs(result.values[p] - problem.truth[p]) / np.max(np.abs(problem.truth[p]))))
                           for p in free)
    print(f"\nrelative error with 60 hot pixels: {errors}")
    assert errors["huber"] < errors["linear"] / 3 and errors["cauchy"] < errors["linear"] / 3


def test_saturated_pixels_are_counted_in_the_report():
    scene = phongfit.default_scene()
    free = ["objects.cylinder.material.specular"]
    _, render_fn = phongfit.parametrize(scene, free)
    target = np.asarray(render_fn({free[0]: jnp.array([0.2, 0.2, 0.2])}))
    result = phongfit.fit(scene, target, free)
    assert result.saturated == {"clamped": 0, "stuck": 0}
    assert result.values[free[0]] == pytest.approx([0.2, 0.2, 0.2], rel=1e-3)
    bright = np.asarray(render_fn({free[0]: jnp.array([3.0, 3.0, 3.0])}))
    clipped = phongfit.fit(scene, bright, free)
    print("\n" + clipped.report())
    assert clipped.saturated["clamped"] > 0
    assert "clamped at 1 in the fit carry no gradient" in clipped.report()


def test_multi_start_finds_a_light_a_single_bad_start_misses():
    problem = load_problem(ROOT / "fitting" / "shaded_cylinder_light.toml")
    scene, target = problem.views[0][0], problem.targets()[0]
    far_side = phongfit.load_scene({**phongfit.scene_to_dict(scene), "lights": [
        {**phongfit.scene_to_dict(scene)["lights"][0], "position": [-60.0, -90.0, 20.0, 1.0]}]})
    single = phongfit.fit(far_side, target, list(problem.free), starts=1)
    multi = phongfit.fit(far_side, target, list(problem.free), starts=8)
    print(f"\nsingle start: cost {single.cost:.3g}; 8 starts: cost {multi.cost:.3g}")
    assert multi.cost < 1e-6 and not problem.check(multi)
    assert multi.cost <= single.cost


@pytest.mark.parametrize("solver", ["lm", "bfgs"])
def test_the_jacobian_a_solve_returns_is_the_one_at_its_best_solution(solver):
    # The Gauss–Newton solvers' Jacobian is read from their state at the last accepted point;
    # BFGS's is evaluated. Both must be those of the best start's solution, which a fit reports.
    from phongfit import _fit

    problem = load_problem(ROOT / "fitting" / "shaded_cylinder_light.toml")
    free = list(problem.free)
    setup = _fit._setup([problem.views[0][0]], [problem.targets()[0]], [None], free, include_background=False,
                        loss="linear", loss_scale=0.05, starts=4, seed=0)
    optimiser, config = _fit._optimiser(solver, 1e-7, 1e-9, False)
    z_starts = jnp.asarray(setup.z_starts, jnp.float32)
    compiled, dynamic = _fit._compiled_solver(setup.problem, z_starts, optimiser, config, 30)
    (zs, costs, _, _), (residual, jacobian) = compiled(dynamic)
    best = int(_fit._best(costs))
    assert len(set(np.round(np.asarray(costs), 6))) > 1  # the starts end apart: picking the best matters
    at_best = setup.problem.residuals(zs[best])
    np.testing.assert_allclose(residual, at_best, atol=1e-6)
    expected = jax.jacfwd(setup.problem.residuals)(zs[best])
    np.testing.assert_allclose(jacobian, expected, rtol=1e-4, atol=1e-6 * float(jnp.max(jnp.abs(expected))))


def test_a_noisy_fit_stops_once_stationary_where_plain_lm_runs_to_max_steps(monkeypatch):
    # On noisy targets plain optimistix LM rejects step after step at the float32 floor of the
    # cost's change (optimistix #195); the stationarity test ends the solve with the same values.
    import optimistix as optx

    from phongfit import _fit

    problem = load_problem(ROOT / "fitting" / "two_objects_two_lights.toml")
    stopped = problem.solve(eight_bit=True, noise=0.01, seed=1)
    monkeypatch.setitem(_fit.SOLVERS, "lm", optx.LevenbergMarquardt)
    monkeypatch.setattr(_fit, "_COMPILED", {})
    plain = problem.solve(eight_bit=True, noise=0.01, seed=1)
    print(f"\nsteps: {plain.num_steps} plain ({plain.message}), {stopped.num_steps} with the stationarity test")
    assert "max_steps" in plain.message
    assert stopped.converged and "max_steps" not in stopped.message and stopped.num_steps <= 10
    for path in problem.free:
        assert np.all(np.abs(stopped.values[path] - plain.values[path]) <= 0.01 * stopped.stderr[path])


def test_the_stationarity_test_is_the_gauss_newton_decrease():
    # r = u + v, u in the range of J and v orthogonal to it: a full Gauss–Newton step lowers the
    # cost by ½‖u‖², which the test must set against STATIONARY·½σ̂², for a J with very different
    # column scales, for one with a held (zero) column, and with u along the weak direction of
    # two columns 0.1° apart, which float32 normal equations cannot resolve.
    import lineax as lx
    import optimistix as optx

    from phongfit import _solvers

    rng = np.random.default_rng(0)
    m, n = 200, 4
    k = _solvers.STATIONARY / (m - n)
    for case in ("scales", "held", "entangled"):
        J = rng.normal(size=(m, n)) * np.array([1.0, 30.0, 0.01, 2.0])
        if case == "held":
            J[:, 1] = 0.0
        if case == "entangled":
            J[:, 3] = J[:, 0] / np.linalg.norm(J[:, 0]) + 1.7e-3 * rng.normal(size=m) / np.sqrt(m)
        basis, values, _ = np.linalg.svd(J[:, np.abs(J).sum(axis=0) > 0] / np.linalg.norm(J, axis=0)[np.abs(J).sum(axis=0) > 0],
                                         full_matrices=False)
        v = rng.normal(size=m)
        v -= basis @ (basis.T @ v)
        u = basis[:, -1] if case == "entangled" else basis @ rng.normal(size=basis.shape[1])
        for c, expected in ((0.95, True), (1.05, False)):
            # ½‖u‖² = c·STATIONARY·½(‖u‖² + ‖v‖²)/(m − n)
            r = u * np.sqrt(c * k * (v @ v) / (1 - c * k) / (u @ u)) + v
            f_info = optx.FunctionInfo.ResidualJac(jnp.asarray(r, jnp.float32),
                                                   lx.MatrixLinearOperator(jnp.asarray(J, jnp.float32)))
            assert bool(_solvers._stationary(f_info)) is expected
