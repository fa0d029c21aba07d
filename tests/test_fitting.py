"""Fitting: parametrize's render_fn, bounded values, the fitting problems' expected outcomes,
honest standard errors on noisy 8-bit targets, and the CLI."""

import concurrent.futures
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
from helpers import COUNTED

import phongfit
from phongfit import internals, load_problem

ROOT = pathlib.Path(__file__).resolve().parents[1]
PROBLEMS = sorted((ROOT / "fitting").glob("*.toml"))
# those whose targets are rendered from their truth: a problem with a target file of its own (a
# foreign render, fitting/mitsuba_lambert_sphere.toml) has no noise-free target its model matches
SYNTHESISED = [p for p in PROBLEMS if load_problem(p).synthesised]
# over ~20 s on their own: the spots' searches between solves (most of it compiling the programs
# of their structures), and three views of the trackball
SLOW_PROBLEMS = ("spot_direction_cutoff_exponent", "torus_spot_floor", "light_frame_trackball")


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
    data = {
        "light_model": {"two_side": True},
        "lights": [{}],
        "objects": [{"mesh": {"primitive": "sphere"}, "back_material": {"diffuse": [0, 1, 0, 1]}}],
    }
    scene = phongfit.load_scene(data)
    params, render_fn = phongfit.parametrize(scene, ["objects.0.material.ambient_and_diffuse"])
    lighting = render_fn.model.with_params({"objects.0.material.ambient_and_diffuse": jnp.array([0.1, 0.2, 0.3])})
    assert lighting.materials[0].ambient[:3].tolist() == pytest.approx([0.1, 0.2, 0.3])
    assert lighting.materials[0].diffuse[:3].tolist() == pytest.approx([0.1, 0.2, 0.3])
    assert lighting.back_materials[0].ambient[:3].tolist() == pytest.approx([0.1, 0.2, 0.3])  # follows the front
    assert lighting.back_materials[0].diffuse[:3].tolist() == [0.0, 1.0, 0.0]  # set by GL_BACK: kept


@pytest.mark.parametrize("z", [-1e3, -30.0, 0.0, 30.0, 1e3])
def test_reparameterised_values_stay_in_gl_ranges(z):
    scene = phongfit.load_scene(
        {"lights": [{"position": [0, 0, 5, 1], "spot_cutoff": 30.0}], "objects": [{"mesh": {"primitive": "sphere"}}]}
    )
    paths = [
        "objects.0.material.shininess",
        "lights.0.spot_cutoff",
        "lights.0.spot_exponent",
        "lights.0.linear_attenuation",
        "objects.0.material.specular",
        "lights.0.spot_direction",
    ]
    for path in paths:
        p = internals.resolve(scene, path)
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


@pytest.mark.parametrize(
    "path, message",
    [
        ("lights.3.position", "no GL_LIGHT3 in the scene"),
        ("lights.0.positon", "did you mean 'position'?"),
        ("objects.cylinder.material.shine", "is not one of"),
        ("objects.teapot.material.shininess", "no object 'teapot'"),
        ("objects.cylinder.back_material.diffuse", None),  # two_side is on in the ShadedCylinder: valid
        ("lights.0.spot_cutoff", "is not a spot"),
    ],
)
def test_bad_free_paths_say_what_is_valid(path, message):
    scene = phongfit.default_scene()
    if message is None:
        internals.resolve(scene, path)
        return
    with pytest.raises(phongfit.ArgumentError, match=message):
        internals.resolve(scene, path)


@pytest.mark.parametrize(
    "problem_file",
    [pytest.param(p, id=p.stem, marks=pytest.mark.slow if p.stem in SLOW_PROBLEMS else ()) for p in SYNTHESISED],
)
def test_fitting_problem_noise_free_float_target_meets_its_expected_outcome(problem_file):
    problem = load_problem(problem_file)
    result = problem.solve()
    failures = problem.check(result, rtol=1e-3)
    print(f"\n{problem.name}: {result.num_steps} steps, cost {result.cost:.3g}; {failures or 'met'}")
    assert not failures, result.report()
    for path in problem.free:
        if path in problem.entangled:
            assert np.all(np.isinf(result.stderr[path]))


@pytest.mark.parametrize("rim", ["kept", "masked out"])
def test_a_foreign_target_is_fitted_from_its_file_with_honest_standard_errors(rim):
    """Mitsuba's sphere (data_synthetic/make_foreign.py): solve() fits the shipped file, as it is
    whatever noise is asked for, and lands near the light's true position, if not to 1e-3: the
    tessellated, Gouraud-shaded sphere and the pixel centres are not Mitsuba's image. Its residuals
    are correlated, not noise: the report says so, and the widened errors cover the truth. With
    the rim masked out, what is left is a smooth bias no spread of the residuals shows (the truth
    was 3.5, 5.7 and 12.4 errors away): the shift of the fit were the scene drawn finer covers it."""
    problem = load_problem(ROOT / "fitting" / "mitsuba_lambert_sphere.toml")
    ((scene, target),) = problem.views
    assert not problem.synthesised and target.is_file()
    assert problem.targets(eight_bit=True, noise=0.01) == [target]
    image = phongfit.read_image(target)
    assert image.shape == (scene.camera.height, scene.camera.width, 4)
    if rim == "kept":
        result = problem.solve()
    else:  # the pixels Mitsuba covers fully, and phongfit's sphere too
        result = phongfit.fit(
            scene, target, problem.free, mask=(image[..., 3] >= 1.0) & phongfit.prepare(scene).covered()
        )
    assert "drawn finer" in result.report()
    truth = problem.truth["lights.0.position"]
    error = np.linalg.norm(result.values["lights.0.position"] - truth) / np.linalg.norm(truth)
    z = np.abs(result.values["lights.0.position"] - truth) / result.stderr["lights.0.position"]
    print(f"\n{problem.name}: {result.values['lights.0.position']} vs {truth}, relative error {error:.2e}, z {z}")
    assert result.converged and error < 0.01, result.report()
    assert np.all(z <= 3) and "model mismatch: residuals correlated" in result.report(), result.report()
    assert not problem.check(result)  # a foreign problem's outcome: the truth within 3 standard errors


def test_standard_errors_cover_the_truth_on_noisy_8bit_targets():
    problem = load_problem(ROOT / "fitting" / "highlight_shininess_specular.toml")
    seeds, zs, widened = range(40), [], []
    for seed in seeds:
        result = problem.solve(eight_bit=True, noise=0.01, seed=seed)
        widened.append(result.mismatch.widened)
        assert "model mismatch" not in result.report()
        for path in problem.free:
            zs.extend(np.ravel(np.abs(result.values[path] - problem.truth[path]) / result.stderr[path]))
    z = np.array(zs)
    covered, total, rms = int(np.sum(z <= 3)), z.size, float(np.sqrt(np.mean(z**2)))
    print(
        f"\n{COUNTED}noisy 8-bit targets: truth within 3 standard errors for {covered} of {total} values "
        f"over {len(seeds)} seeds, RMS z {rms:.2f}; the residuals' correlation widened them by at most "
        f"{max(widened):.3g}x"
    )
    assert covered >= 0.95 * total
    assert 0.7 <= rms <= 1.3  # calibrated both ways: errors neither too small nor too large
    assert max(widened) <= 2.0  # an in-model target's errors stay within 2x of the independent-noise model's


def test_standard_errors_are_calibrated_on_noise_free_8bit_targets():
    """12 truths of the ShadedCylinder (48², the light's position and the shininess; 48 values),
    each a noise-free 8-bit render fitted in one batch: the rounding is the only error, and
    (fitted − truth)/stderr has an RMS near 1. It was 0.51 with rounding errors taken as moving
    together over each region of equal 8-bit value, on top of white noise of the residuals'
    variance; 1.8 with white noise alone (the cylinder's shading is flat along its axis, so its
    rounding errors repeat along it)."""
    scene = internals.with_camera(phongfit.default_scene(), {"width": 48, "height": 48})
    free = ["lights.0.position", "objects.cylinder.material.shininess"]
    _, render_fn = phongfit.parametrize(scene, free)
    rng = np.random.default_rng(1)
    truths = [np.r_[50.0, 100.0, 30.0, 0.0] + np.r_[rng.uniform(-15, 15, 3), rng.uniform(5, 30)] for _ in range(12)]
    targets = [
        np.round(255 * np.clip(np.asarray(render_fn({free[0]: t[:3], free[1]: t[3]}))[..., :3], 0, 1)).astype(np.uint8)
        for t in np.float32(truths)
    ]
    results = phongfit.fit_many(scene, targets, free)
    z = np.array(
        [
            (np.r_[r.values[free[0]], r.values[free[1]]] - t) / np.r_[r.stderr[free[0]], r.stderr[free[1]]]
            for r, t in zip(results, truths)
        ]
    )
    rms = float(np.sqrt(np.mean(z**2)))
    print(f"\n{COUNTED}noise-free 8-bit cylinders: RMS z {rms:.2f} over {z.size} values, max |z| {np.abs(z).max():.2f}")
    assert all(r.eight_bit and "model mismatch" not in r.report() for r in results)
    assert 0.7 <= rms <= 1.3


@pytest.mark.parametrize("solver", ["gauss-newton", "bfgs"])
def test_searched_values_need_a_trust_region_solver(solver):
    scene = phongfit.load_scene(ROOT / "fitting" / "scenes" / "spot_on_sphere.toml")
    with pytest.raises(phongfit.ArgumentError, match="lights.0.spot_direction is fitted by a search.*lm or dogleg"):
        phongfit.fit(scene, np.zeros((96, 96, 3), np.float32), ["lights.0.spot_direction"], solver=solver)


@pytest.mark.slow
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
    return subprocess.run(
        [sys.executable, "-m", "phongfit", *args], cwd=cwd, capture_output=True, text=True, timeout=600
    )


@pytest.mark.slow
def test_cli_fit_writes_the_fitted_scene_and_report_and_keeps_inputs(tmp_path):
    target = ROOT / "data_synthetic" / "shaded_cylinder" / "light_moved_shininess_25.exr"
    scene = pathlib.Path(phongfit.__file__).parent / "scenes" / "shaded_cylinder.toml"
    out, report = tmp_path / "fitted.toml", tmp_path / "report.json"
    result = run_cli(
        "fit",
        str(scene),
        "--target",
        str(target),
        "--free",
        "lights.0.position",
        "objects.cylinder.material.shininess",
        "--starts",
        "1",
        "-o",
        str(out),
        "--report",
        str(report),
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    fitted = phongfit.load_scene(out)
    assert fitted.lights[0].position[:3] == pytest.approx([40.0, 80.0, 50.0], rel=1e-3)
    assert float(fitted.objects[0].material.shininess) == pytest.approx(25.0, rel=1e-3)
    assert json.loads(report.read_text())["converged"] is True
    again = run_cli(
        "fit", str(scene), "--target", str(target), "--free", "lights.0.position", "-o", str(target), cwd=tmp_path
    )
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


@pytest.mark.slow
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
        errors[loss] = max(
            float(np.max(np.abs(result.values[p] - problem.truth[p]) / np.max(np.abs(problem.truth[p])))) for p in free
        )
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
    far_side = phongfit.load_scene(
        {
            **phongfit.scene_to_dict(scene),
            "lights": [{**phongfit.scene_to_dict(scene)["lights"][0], "position": [-60.0, -90.0, 20.0, 1.0]}],
        }
    )
    single = phongfit.fit(far_side, target, list(problem.free), starts=1)
    multi = phongfit.fit(far_side, target, list(problem.free), starts=8, history=True)
    print(f"\nsingle start: cost {single.cost:.3g}; 8 starts: cost {multi.cost:.3g}")
    assert multi.cost < 1e-6 and not problem.check(multi)
    assert multi.cost <= single.cost
    assert 0 < len(multi.history) <= multi.num_steps  # the winning start's steps, one cost each


def _moved(x: float, y: float, z: float, flip: float = 1.0) -> list[list[float]]:
    return [[1.0, 0.0, 0.0, x], [0.0, flip, 0.0, y], [0.0, 0.0, flip, z], [0.0, 0.0, 0.0, 1.0]]


# a floor turned over (its back faces, two-sided), a ball lit per vertex and one lit per pixel
EXPLORED = {
    "camera": {"eye": [0.0, -8.0, 8.0], "center": [0.0, 0.0, 0.0], "up": [0.0, 0.0, 1.0], "width": 96, "height": 96},
    "light_model": {"two_side": True},
    "lights": [{"index": 0, "frame": "world", "position": [1.0, 1.0, 4.0, 1.0]}],
    "objects": [
        {
            "name": "underside",
            "mesh": {"primitive": "plane", "size": [8.0, 8.0]},
            "model_matrix": _moved(0.0, 0.0, 0.0, flip=-1.0),
            "back_material": {"diffuse": [0.2, 0.6, 0.2, 1.0]},
        },
        *[
            {
                "name": name,
                "mesh": {"primitive": "sphere", "radius": 1.0, "subdivisions": 3},
                "model_matrix": _moved(x, 0.0, 1.0),
                "lighting": lighting,
                "material": {"specular": [1.0, 1.0, 1.0, 1.0], "shininess": 20.0},
            }
            for name, x, lighting in (("ball", -1.5, "vertex"), ("pixel_ball", 1.5, "pixel"))
        ],
    ],
}


def test_the_exploration_lights_only_the_points_its_pixels_read_with_the_full_problems_residuals_there():
    scene = phongfit.load_scene(EXPLORED)
    moved = phongfit.scene_to_dict(scene)
    moved["lights"][0]["position"] = [-1.0, 2.0, 3.0, 1.0]
    target, free = phongfit.render(phongfit.load_scene(moved)), ["lights.0.position"]
    left = np.zeros((96, 96), bool)
    left[:, :48] = True
    setups = [internals.make_setup([scene], [target], [m], free, phongfit.FitOptions(starts=3)) for m in (None, left)]
    problems = [s.problem for s in setups]
    explored = internals.coarse(problems)  # a batch of two fits: the same pixels and points for both
    shape = lambda p: [np.shape(x) for x in jax.tree_util.tree_leaves(p.models)]
    assert shape(explored[0]) == shape(explored[1])
    for problem, exploration, setup in zip(problems, explored, setups):
        renderer, whole = exploration.models[0].renderer, problem.models[0].renderer
        points = sum(len(p.position) for p in renderer.points)
        gather = np.asarray(renderer.gather)
        assert np.any(gather >= points)  # back colours read, after the front ones
        np.testing.assert_array_equal(np.unique(gather % points), np.arange(points))  # each point lit is read
        assert points < sum(len(p.position) for p in whole.points) / 2
        kept = np.isin(np.asarray(problem.pixels[0]), np.asarray(exploration.pixels[0]))
        assert len(exploration.pixels[0]) == kept.sum() < len(kept) / 2
        for z in jnp.asarray(setup.z_starts, jnp.result_type(float)):
            np.testing.assert_allclose(
                exploration.residuals(z), problem.residuals(z).reshape(-1, 3)[kept].ravel(), rtol=1e-6, atol=1e-6
            )


@pytest.mark.parametrize("solver", ["lm", "bfgs"])
def test_the_jacobian_a_solve_returns_is_the_one_at_its_best_solution(solver):
    # The Gauss–Newton solvers' Jacobian is read from their state at the last accepted point;
    # BFGS's is evaluated. Both must be those of the best start's solution, which a fit reports.
    problem = load_problem(ROOT / "fitting" / "shaded_cylinder_light.toml")
    free = list(problem.free)
    options = phongfit.FitOptions(starts=4)
    setup = internals.make_setup([problem.views[0][0]], [problem.targets()[0]], [None], free, options)
    optimiser = internals.solver_of(solver, options)
    z_starts = jnp.asarray(setup.z_starts, jnp.float32)
    compiled, dynamic = internals.compiled_solver(setup.problem, z_starts, optimiser, 30, False)
    solved = compiled(dynamic, jnp.int32(0))
    (zs, costs), (residual, jacobian) = (solved.z, solved.cost), solved.at_solution
    best = int(internals.best_index(costs))
    assert len(set(np.round(np.asarray(costs), 6))) > 1  # the starts end apart: picking the best matters
    at_best = setup.problem.residuals(zs[best])
    np.testing.assert_allclose(residual, at_best, atol=1e-6)
    expected = jax.jacfwd(setup.problem.residuals)(zs[best])
    np.testing.assert_allclose(jacobian, expected, rtol=1e-4, atol=1e-6 * float(jnp.max(jnp.abs(expected))))


@pytest.mark.slow
def test_a_noisy_fit_stops_once_a_gauss_newton_step_is_under_a_hundredth_of_a_standard_error():
    # On a noisy 8-bit target the residuals stay large at the optimum; the fit stops, successful,
    # once it is stationary: once a full Gauss–Newton step would lower the cost ½‖r‖² by
    # ½‖JJ⁺r‖² <= 1e-4·½σ̂², σ̂² = ‖r‖²/(m − n), i.e. move the values by under 1/100 of a standard
    # error. Checked here independently of the solver's float32 state: r and J at the fitted
    # values recomputed in float64 (parametrize's render_fn, jax.jacfwd), the step by numpy.
    problem = load_problem(ROOT / "fitting" / "two_objects_two_lights.toml")
    noisy = {"eight_bit": True, "noise": 0.01, "seed": 1}
    result = problem.solve(**noisy)
    print(f"\n{result.num_steps} steps: {result.message}")
    assert result.converged and "max_steps" not in result.message and result.num_steps <= 25

    (scene, _), (target,) = problem.views[0], problem.targets(**noisy)
    free = list(problem.free)
    covered = np.zeros(scene.camera.height * scene.camera.width, bool)
    covered[np.asarray(phongfit.prepare(scene).pixel)] = True  # the pixels a fit fits by default
    observed = np.asarray(target, np.float64)[..., :3].reshape(-1, 3)[covered]
    shapes = [np.shape(result.values[path]) for path in free]
    ends = np.cumsum([int(np.prod(shape)) for shape in shapes])
    with jax.enable_x64(True):
        _, render_fn = phongfit.parametrize(scene, free)

        def residuals(x):
            parts = jnp.split(x, ends[:-1])
            image = render_fn({p: v.reshape(shape) for p, v, shape in zip(free, parts, shapes)})
            return jnp.ravel(image.reshape(-1, 4)[covered, :3] - observed)

        x = np.concatenate([np.ravel(np.asarray(result.values[path], np.float64)) for path in free])
        r, J = np.asarray(residuals(x)), np.asarray(jax.jacfwd(residuals)(x))
    (m, n), cost = J.shape, 0.5 * float(r @ r)
    assert m == result.residuals and r.dtype == J.dtype == np.float64
    assert cost == pytest.approx(result.cost, rel=1e-3)
    step = np.linalg.lstsq(J, -r, rcond=None)[0]
    decrease, sigma2 = 0.5 * float(np.sum((J @ step) ** 2)), float(r @ r) / (m - n)
    print(f"a Gauss–Newton step would lower the cost by {decrease:.3g}; 1e-4·½σ̂² is {1e-4 * 0.5 * sigma2:.3g}")
    assert decrease <= 1e-4 * 0.5 * sigma2
    z = {path: np.abs(result.values[path] - problem.truth[path]) / result.stderr[path] for path in free}
    print(f"largest |fitted − true| / stderr: {max(float(np.max(v)) for v in z.values()):.2f}")
    for path in free:
        assert np.all(z[path] <= 3), (path, z[path])


def test_the_stationarity_test_is_the_gauss_newton_decrease():
    # r = u + v, u in the range of J and v orthogonal to it: a full Gauss–Newton step lowers the
    # cost by ½‖u‖², which the test must set against STATIONARY·½σ̂², for a J with very different
    # column scales, for one with a held (zero) column, and with u along the weak direction of
    # two columns 0.1° apart, which float32 normal equations cannot resolve.
    import lineax as lx
    import optimistix as optx

    rng = np.random.default_rng(0)
    m, n = 200, 4
    k = internals.STATIONARY / (m - n)
    for case in ("scales", "held", "entangled"):
        J = rng.normal(size=(m, n)) * np.array([1.0, 30.0, 0.01, 2.0])
        if case == "held":
            J[:, 1] = 0.0
        if case == "entangled":
            J[:, 3] = J[:, 0] / np.linalg.norm(J[:, 0]) + 1.7e-3 * rng.normal(size=m) / np.sqrt(m)
        basis, values, _ = np.linalg.svd(
            J[:, np.abs(J).sum(axis=0) > 0] / np.linalg.norm(J, axis=0)[np.abs(J).sum(axis=0) > 0], full_matrices=False
        )
        v = rng.normal(size=m)
        v -= basis @ (basis.T @ v)
        u = basis[:, -1] if case == "entangled" else basis @ rng.normal(size=basis.shape[1])
        for c, expected in ((0.95, True), (1.05, False)):
            # ½‖u‖² = c·STATIONARY·½(‖u‖² + ‖v‖²)/(m − n)
            r = u * np.sqrt(c * k * (v @ v) / (1 - c * k) / (u @ u)) + v
            f_info = optx.FunctionInfo.ResidualJac(
                jnp.asarray(r, jnp.float32), lx.MatrixLinearOperator(jnp.asarray(J, jnp.float32))
            )
            assert bool(internals.stationary(f_info)) is expected


def small_cylinder(light_position) -> phongfit.Scene:
    """The ShadedCylinder at 32x32, its light at `light_position` (eye coordinates, w = 1)."""
    data = phongfit.scene_to_dict(phongfit.default_scene())
    data["camera"].update(width=32, height=32)
    data["camera"].pop("aspect", None)
    data["lights"][0]["position"] = [*map(float, light_position), 1.0]
    return phongfit.load_scene(data)


def test_two_fits_in_threads_keep_their_own_history():
    # Two fits at once in one process (as a server or a notebook might run them): each keeps
    # its own cost history, the one it has when run alone.
    free = ["lights.0.position"]
    start = small_cylinder([50.0, 100.0, 30.0])
    targets = [
        np.asarray(phongfit.render(small_cylinder(p)))[..., :3] for p in ([40.0, 80.0, 50.0], [70.0, 110.0, 15.0])
    ]

    def fit(target):
        return phongfit.fit(start, target, free, starts=1, history=True)

    alone = [fit(target) for target in targets]
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        together = list(pool.map(fit, targets))
    assert alone[0].history != alone[1].history  # two different fits
    for own, concurrent_ in zip(alone, together):
        print(f"\n{len(own.history)} costs in {own.num_steps} steps alone; {len(concurrent_.history)} in a thread")
        assert own.converged and own.history
        for result in (own, concurrent_):
            assert 0 < len(result.history) <= result.num_steps
            assert result.history[-1] == pytest.approx(result.cost, rel=1e-5)
            assert all(later <= earlier for earlier, later in zip(result.history, result.history[1:]))
        assert len(concurrent_.history) == len(own.history)
        np.testing.assert_allclose(concurrent_.history, own.history, rtol=1e-6)
        assert concurrent_.num_steps == own.num_steps and concurrent_.cost == pytest.approx(own.cost, rel=1e-6)


def test_the_demos_errors_cover_what_float32_rounding_moves():
    """`phongfit demo`'s problem: a float32 render of the model itself, fitted from the scene's
    own values. What is left is rounding, correlated as a moved light would be; the errors
    cover the truth."""
    truth = {"lights.0.position": np.array([40.0, 80.0, 50.0]), "objects.cylinder.material.shininess": 25.0}
    scene = phongfit.default_scene()
    _, render_fn = phongfit.parametrize(scene, list(truth))
    target = np.asarray(render_fn({k: np.asarray(v, np.float32) for k, v in truth.items()}))
    result = phongfit.fit(scene, target, list(truth), starts=1)
    z = {path: np.abs(result.values[path] - value) / result.stderr[path] for path, value in truth.items()}
    print(f"\n|fitted − true| / stderr: {z}")
    assert result.converged and all(np.all(v <= 3) for v in z.values()), result.report()
