"""Fit solvers side by side: optimistix Levenberg–Marquardt (`phongfit.fit`), SciPy's
finite-difference trust-region least squares, and an optax Adam loop in the PyTorch3D style.

Two synthetic problems, each fitted by every method from the same start to a target rendered at
known true values, with one residual definition (RGB of the pixels an object covers):

  * shaded_cylinder  – `phongfit.default_scene()` (256x256): lights.0.position and the cylinder's
                       shininess; truth [40, 80, 50] and 25, start [50, 100, 30] and 10.
  * highlight_shininess_specular – `fitting/highlight_shininess_specular.toml` (96x96): the sphere's
                       shininess and specular colour; start: the scene's values.

It is a benchmark, not a test: it prints one table measured in this run (`--json`: the same as
JSON; progress goes to stderr) and says whether the issue's targets hold; it does not fail when
they do not. About 2.5 minutes on 2 CPU cores.

    python benchmarks/fit_solvers.py [--json] [--adam-steps N] [--adam-budget SECONDS] [--repeats N]
"""

import argparse
import dataclasses
import datetime
import json
import os
import pathlib
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import phongfit
from phongfit.internals import Interval, NonNegative, Scaled, flatten

try:
    import optax
    import scipy
    import scipy.optimize
except ImportError as error:  # pragma: no cover
    sys.exit(f"fit_solvers.py needs the bench extra (pip install -e '.[bench]'): {error}")

ROOT = pathlib.Path(__file__).resolve().parents[1]
ADAM_LEARNING_RATES = (1e-3, 3e-3, 1e-2, 3e-2, 1e-1)
TARGET_ERROR, TARGET_STEPS, TARGET_SPEEDUP, TARGET_EVAL_RATIO = 1e-3, 30, 10.0, 10.0


def log(*args):
    print(*args, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------------------------
# Problems


@dataclasses.dataclass
class Problem:
    name: str
    scene: object
    free: list
    truth: dict  # path -> np.ndarray (float32), the scene file's units
    start: dict  # path -> np.ndarray (float32)
    render_fn: object
    pixels: np.ndarray  # covered flat pixel indices
    target: np.ndarray  # (H, W, 4) float32 render at the truth

    @property
    def size(self):
        return f"{self.scene.camera.width}x{self.scene.camera.height}"

    @property
    def residuals(self):
        return 3 * len(self.pixels)

    def residual(self, params):
        """RGB differences over the covered pixels, flattened (one definition for all methods)."""
        target = jnp.asarray(self.target.reshape(-1, 4)[self.pixels, :3])
        return (self.render_fn(params).reshape(-1, 4)[self.pixels, :3] - target).ravel()

    def error(self, values) -> float:
        """max |fitted − truth| / max |truth| over all free values."""
        fitted = np.concatenate([np.ravel(np.asarray(values[p], np.float64)) for p in self.free])
        truth = np.concatenate([np.ravel(self.truth[p]).astype(np.float64) for p in self.free])
        return float(np.max(np.abs(fitted - truth)) / np.max(np.abs(truth)))


def make_problem(name, scene, free, truth) -> Problem:
    params, render_fn = phongfit.parametrize(scene, free)
    start = {k: np.asarray(v, np.float32) for k, v in params.items()}
    truth = {k: np.asarray(truth[k], np.float32).reshape(np.shape(start[k])) for k in free}
    target = np.asarray(jax.jit(render_fn)(truth), np.float32)
    pixels = np.unique(np.asarray(render_fn.model.renderer.pixel))
    return Problem(name, scene, list(free), truth, start, render_fn, pixels, target)


def problems() -> list[Problem]:
    cylinder = make_problem(
        "shaded_cylinder",
        phongfit.default_scene(),
        ["lights.0.position", "objects.cylinder.material.shininess"],
        {"lights.0.position": [40.0, 80.0, 50.0], "objects.cylinder.material.shininess": 25.0},
    )
    spec = phongfit.load_problem(ROOT / "fitting" / "highlight_shininess_specular.toml")
    sphere = make_problem(spec.name, spec.views[0][0], list(spec.free), spec.truth)
    return [cylinder, sphere]


# ----------------------------------------------------------------------------------------------
# 1. optimistix Levenberg–Marquardt through phongfit.fit


def run_lm(problem: Problem, repeats: int) -> list[dict]:
    """Two calls of phongfit.fit (the 2nd re-uses the compiled solve), then `repeats` − 1 more warm
    calls whose run times only feed the median (the machine is noisy)."""
    rows = []
    for call in (1, 2):
        result = phongfit.fit(problem.scene, problem.target, problem.free, starts=1)
        check = problem.residual({k: jnp.asarray(v, jnp.float32) for k, v in result.values.items()})
        rows.append(
            {
                "method": "optimistix LM" + (" (2nd call)" if call == 2 else ""),
                "problem": problem.name,
                "steps": result.num_steps,
                "evals": result.num_steps + 1,
                "compile_s": result.compile_time,
                "run_s": result.run_time,
                "cost": result.cost,
                "cost_recomputed": float(0.5 * jnp.sum(check * check)),
                "error": problem.error(result.values),
                "converged": result.converged,
                "values": {k: np.asarray(v).tolist() for k, v in result.values.items()},
            }
        )
    warm = [rows[1]["run_s"]]
    for _ in range(max(repeats, 1) - 1):
        warm.append(phongfit.fit(problem.scene, problem.target, problem.free, starts=1).run_time)
    rows[1]["warm_run_s"] = warm
    rows[1]["warm_median_s"] = float(np.median(warm))
    return rows


# ----------------------------------------------------------------------------------------------
# 2. SciPy least_squares, trust-region reflective, 2-point finite differences, natural units


def run_scipy(problem: Problem) -> dict:
    shapes = [np.shape(problem.start[p]) for p in problem.free]
    sizes = [int(np.prod(s)) for s in shapes]
    offsets = np.cumsum([0] + sizes)
    low, high = [], []
    for p, size in zip(problem.render_fn.model.parameters, sizes):
        t = p.transform
        if isinstance(t, Interval):  # shininess in [0, 128]
            bounds = (t.low, t.high)
        elif isinstance(t, NonNegative):  # colours >= 0, as phongfit constrains them
            bounds = (0.0, np.inf)
        elif isinstance(t, Scaled):  # positions unbounded
            bounds = (-np.inf, np.inf)
        else:
            raise NotImplementedError(f"no natural-units bounds for {p.path} ({type(t).__name__})")
        low += [bounds[0]] * size
        high += [bounds[1]] * size

    def unflatten(x):
        return {p: x[a:b].reshape(s) for p, a, b, s in zip(problem.free, offsets[:-1], offsets[1:], shapes)}

    residual = jax.jit(lambda x: problem.residual(unflatten(x)))
    x0 = np.concatenate([np.ravel(problem.start[p]) for p in problem.free]).astype(np.float64)

    t0 = time.perf_counter()
    np.asarray(residual(jnp.asarray(x0, jnp.float32)))
    compile_s = time.perf_counter() - t0

    calls = [0]

    def fun(x):
        calls[0] += 1
        return np.asarray(residual(jnp.asarray(x, jnp.float32)))  # float32: scipy picks √eps32 steps

    t0 = time.perf_counter()
    res = scipy.optimize.least_squares(fun, x0, jac="2-point", method="trf", bounds=(low, high), x_scale="jac")
    run_s = time.perf_counter() - t0
    values = unflatten(res.x)
    return {
        "method": "scipy trf 2-point",
        "problem": problem.name,
        "steps": int(res.njev),
        "evals": calls[0],
        "nfev": int(res.nfev),
        "compile_s": compile_s,
        "run_s": run_s,
        "cost": float(res.cost),
        "error": problem.error(values),
        "converged": bool(res.status > 0),
        "message": res.message,
        "values": {k: np.asarray(v).tolist() for k, v in values.items()},
    }


# ----------------------------------------------------------------------------------------------
# 3. optax Adam, a PyTorch3D-style loop: jitted value_and_grad step, Python loop, cost checked
#    every step (one device sync per step, as `loss.item()` in PyTorch)


def run_adam(problem: Problem, target_cost: float, max_steps: int, budget_s: float) -> tuple[dict, list[dict]]:
    encode, decode, n = flatten(problem.render_fn.model.parameters)
    z0 = jnp.asarray(encode(problem.start), jnp.float32)
    m = problem.residuals
    optimiser = optax.inject_hyperparams(optax.adam)(learning_rate=ADAM_LEARNING_RATES[0])

    def loss(z):
        r = problem.residual(decode(z))
        return jnp.mean(r * r)

    def natural(z):
        return jnp.concatenate([jnp.ravel(v) for v in decode(z).values()])

    def step(z, state):
        value, grad = jax.value_and_grad(loss)(z)
        updates, state = optimiser.update(grad, state, z)
        return optax.apply_updates(z, updates), state, value, natural(z)

    state0 = optimiser.init(z0)
    t0 = time.perf_counter()
    step = jax.jit(step).lower(z0, state0).compile()  # one program for every learning rate
    compile_s = time.perf_counter() - t0
    final_cost = jax.jit(lambda z: 0.5 * m * loss(z))
    final_cost(z0).block_until_ready()

    truth = np.concatenate([np.ravel(problem.truth[p]) for p in problem.free]).astype(np.float64)
    scale = np.max(np.abs(truth))

    # Per-step time, measured before committing to 5000 steps.
    z, state = z0, state0
    for _ in range(5):
        z, state, value, _ = step(z, state)
        float(value)
    t0 = time.perf_counter()
    for _ in range(50):
        z, state, value, values = step(z, state)
        float(value)
    per_step = (time.perf_counter() - t0) / 50
    per_lr_budget = budget_s / len(ADAM_LEARNING_RATES)
    steps_cap = min(max_steps, max(1, int(per_lr_budget / per_step)))
    log(
        f"  adam: {per_step * 1e3:.2f} ms/step measured, so {max_steps} steps take ~{per_step * max_steps:.0f} s per "
        "learning rate"
        + (
            f"; over the budget: capping at {steps_cap} steps ({per_lr_budget:.1f} s each) and extrapolating"
            if steps_cap < max_steps
            else ""
        )
    )

    def one_run(lr):
        state = optimiser.init(z0)
        state.hyperparams["learning_rate"] = jnp.asarray(lr, state.hyperparams["learning_rate"].dtype)
        z = z0
        reached = None
        t0 = time.perf_counter()
        k = 0
        while k < steps_cap:
            z_next, state, value, _ = step(z, state)
            cost = float(value) * m / 2  # ½Σr² at z (before this update): loss.item()
            if cost <= target_cost:
                reached = k
                break
            z = z_next
            k += 1
        run_s = time.perf_counter() - t0
        # Untimed replay of the same program from the same start (the same trajectory) for the first
        # step whose values are within TARGET_ERROR of the truth; its time ≈ that step × the timed rate.
        replay, replay_state, err_step = z0, optimiser.init(z0), None
        replay_state.hyperparams["learning_rate"] = jnp.asarray(lr, replay_state.hyperparams["learning_rate"].dtype)
        evals = k + 1 if reached is not None else k  # value+gradient evaluations; k updates reach z
        for j in range(evals):
            replay, replay_state, _, values = step(replay, replay_state)
            if np.max(np.abs(np.asarray(values, np.float64) - truth)) / scale <= TARGET_ERROR:
                err_step = j
                break
        err_time = None if err_step is None else err_step * run_s / max(evals, 1)
        values = decode(z)
        row = {
            "method": "optax Adam",
            "problem": problem.name,
            "learning_rate": lr,
            "steps": k,
            "evals": evals,
            "compile_s": compile_s,
            "run_s": run_s,
            "cost": float(final_cost(z)),
            "error": problem.error(values),
            "reached_target_cost": reached is not None,
            "steps_cap": steps_cap,
            "max_steps": max_steps,
            "premeasured_per_step_s": per_step,
            "per_step_s": run_s / max(evals, 1),
            "extrapolated_max_steps_s": None if steps_cap == max_steps else run_s / max(evals, 1) * max_steps,
            "error_1e-3_step": err_step,
            "error_1e-3_s": err_time,
            "values": {key: np.asarray(v).tolist() for key, v in values.items()},
        }
        log(f"  adam lr={lr:g}: {k} steps, cost {row['cost']:.3g}, error {row['error']:.2e}, {run_s:.2f} s")
        return row

    def rank(row):  # reached LM's cost soonest; else lowest cost reached
        return (0, row["steps"]) if row["reached_target_cost"] else (1, row["cost"])

    sweep = [one_run(lr) for lr in ADAM_LEARNING_RATES]
    # If the best learning rate is at an end of the grid, extend the grid that way (twice at most),
    # so that Adam is not handicapped by the grid.
    for _ in range(2):
        rates = sorted(r["learning_rate"] for r in sweep)
        best_lr = min(sweep, key=rank)["learning_rate"]
        if best_lr == rates[-1]:
            sweep.append(one_run(float(f"{rates[-1] * (10**0.5):.2g}")))
        elif best_lr == rates[0]:
            sweep.append(one_run(float(f"{rates[0] / (10**0.5):.2g}")))
        else:
            break
    sweep.sort(key=lambda r: r["learning_rate"])

    best = dict(min(sweep, key=rank))
    best["method"] = f"optax Adam lr={best['learning_rate']:g}"
    return best, sweep


# ----------------------------------------------------------------------------------------------
# Report


def machine() -> dict:
    cpu = platform.processor()
    if not cpu:
        try:
            cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
        except (OSError, StopIteration):
            cpu = platform.machine()
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "processor": cpu,
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "optimistix": _version("optimistix"),
        "optax": optax.__version__,
        "scipy": scipy.__version__,
        "phongfit": _version("phongfit"),
    }


def _version(name):
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "?"


def summarise(results: dict) -> dict:
    """Ratios and the issue's targets, per problem."""
    out = {}
    for name, r in results.items():
        lm, lm2, fd, adam = r["lm"][0], r["lm"][1], r["scipy"], r["adam"]
        adam_time = (
            adam["run_s"]
            if adam["steps_cap"] == adam["max_steps"] or adam["reached_target_cost"]
            else adam["extrapolated_max_steps_s"]
        )
        out[name] = {
            "lm_vs_adam_speed": adam_time / lm["run_s"],
            "lm_2nd_vs_adam_speed": adam_time / lm2["run_s"],
            "lm_warm_median_vs_adam_speed": adam_time / lm2["warm_median_s"],
            "lm_warm_median_s": lm2["warm_median_s"],
            "adam_reached_lm_cost": adam["reached_target_cost"],
            "adam_time_s": adam_time,
            "adam_time_extrapolated": adam_time != adam["run_s"],
            "fd_vs_lm_evals": fd["evals"] / lm["evals"],
            "lm_jvp_evals": lm["steps"] * (r["unknowns"] + 1) + 1,
        }
    s = out["shaded_cylinder"]
    lm = results["shaded_cylinder"]["lm"][0]
    speed = s["lm_warm_median_vs_adam_speed"]
    targets = {
        "lm_1e-3_in_30_steps": {
            "holds": lm["error"] <= TARGET_ERROR and lm["steps"] <= TARGET_STEPS,
            "measured": f"relative error {lm['error']:.2e} in {lm['steps']} steps",
        },
        "lm_10x_faster_than_adam": {
            "holds": speed >= TARGET_SPEEDUP,
            "measured": f"{speed:.1f}x with LM's median warm run time (1st call {s['lm_vs_adam_speed']:.1f}x, "
            f"2nd call {s['lm_2nd_vs_adam_speed']:.1f}x); Adam "
            + (
                "reached LM's cost"
                if s["adam_reached_lm_cost"]
                else "never reached LM's cost, so the true ratio is larger"
            ),
        },
        "lm_10x_fewer_evals_than_fd": {
            "holds": s["fd_vs_lm_evals"] >= TARGET_EVAL_RATIO,
            "measured": f"{s['fd_vs_lm_evals']:.1f}x ({results['shaded_cylinder']['scipy']['evals']} vs {lm['evals']})",
        },
    }
    return {"ratios": out, "targets": targets}


def table(header: dict, results: dict, summary: dict) -> str:
    lines = [
        "phongfit fit-solver benchmark",
        f"date: {header['date']}",
        f"machine: {header['processor']} ({header['machine']}), os.cpu_count() = {header['cpu_count']}, "
        f"{header['platform']}",
        f"jax {header['jax']} ({header['jax_backend']}), optimistix {header['optimistix']}, optax {header['optax']}, "
        f"scipy {header['scipy']}, python {header['python']}",
        "",
    ]
    for name, r in results.items():
        lines.append(
            f"{name}: {r['size']}, {r['residuals']} residuals, {r['unknowns']} unknowns ({', '.join(r['free'])}); "
            f"truth {_short(r['truth'])}, start {_short(r['start'])}"
        )
    lines.append("")
    cols = [
        "method",
        "problem",
        "steps",
        "model evals",
        "compile s",
        "run s",
        "final cost ½Σr²",
        "final rel. param error",
    ]
    rows = []
    for name, r in results.items():
        for row in [*r["lm"], r["scipy"], r["adam"]]:
            steps = str(row["steps"])
            if row.get("steps_cap") is not None and row["steps_cap"] < row["max_steps"]:
                steps += f" (cap; {row['max_steps']} extrapolated {row['extrapolated_max_steps_s']:.0f} s)"
            rows.append(
                [
                    row["method"],
                    name,
                    steps,
                    str(row["evals"]),
                    f"{row['compile_s']:.2f}",
                    f"{row['run_s']:.3f}",
                    f"{row['cost']:.3g}",
                    f"{row['error']:.2e}",
                ]
            )
    widths = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    fmt = lambda cells: " | ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))
    lines += [fmt(cols), "-+-".join("-" * w for w in widths), *map(fmt, rows)]
    lines += [
        "",
        "model evals: LM = steps + 1: each step is 1 linearisation (P JVPs) per step — jax.linearize at the trial",
        "  point (1 primal render) and the P Jacobian columns materialised for its QR solve — plus the final residual;",
        "  counted as P + 1 forward passes per step it is the 'LM forward passes' figure below.",
        "  scipy = every call of the residual (nfev + P per finite-difference Jacobian); steps = njev.",
        "  Adam = one value+gradient (reverse mode) per step; it stops when ½Σr² <= LM's final cost, or after its cap.",
        "  Adam's loop syncs once per step (float(loss), as loss.item() in PyTorch3D); its 'error <= 1e-3 from step'",
        "  comes from an untimed replay of the same program, its time ≈ that step × the timed per-step rate.",
        "compile s: LM = phongfit.fit's whole-solve XLA compile (cached: ~0 on the 2nd call); scipy = jit of the",
        "  residual; Adam = jit of the step. run s excludes compile. LM tolerances rtol 1e-7, atol 1e-9 (phongfit's",
        "  defaults); scipy ftol = xtol = gtol = 1e-8 (its defaults), float32 residuals, so steps of √eps32.",
        "",
        "Adam learning-rate sweep (one compiled step, learning rate injected; best = reached LM's cost soonest, else",
        "lowest final cost; the grid is extended past its end when the best rate is at that end):",
    ]
    for name, r in results.items():
        for row in r["adam_sweep"]:
            reached = (
                f"reached LM's cost at step {row['steps']}" if row["reached_target_cost"] else "did not reach LM's cost"
            )
            at = (
                f"; error <= 1e-3 from step {row['error_1e-3_step']} (~{row['error_1e-3_s']:.2f} s)"
                if row["error_1e-3_step"] is not None
                else "; error never <= 1e-3"
            )
            lines.append(
                f"  {name:<30} lr {row['learning_rate']:<6g} {row['steps']:>5} steps {row['run_s']:7.2f} s  "
                f"cost {row['cost']:.3g}  error {row['error']:.2e}  ({reached}{at})"
            )
    lines += ["", "ratios:"]
    for name, s in summary["ratios"].items():
        r = results[name]
        adam = r["adam"]
        how = (
            "to LM's cost"
            if s["adam_reached_lm_cost"]
            else (
                f"to its {adam['max_steps']}-step end"
                + (" (extrapolated)" if s["adam_time_extrapolated"] else "")
                + f", never reaching LM's cost {r['lm'][0]['cost']:.3g}"
            )
        )
        lines.append(
            f"  {name}: LM {s['lm_warm_median_vs_adam_speed']:.1f}x faster than Adam (median warm LM run "
            f"{s['lm_warm_median_s']:.3f} s of {len(r['lm'][1]['warm_run_s'])} calls; 1st call "
            f"{s['lm_vs_adam_speed']:.1f}x, 2nd call {s['lm_2nd_vs_adam_speed']:.1f}x); "
            f"Adam {s['adam_time_s']:.2f} s {how}"
        )
        lines.append(
            f"  {name}: LM {s['fd_vs_lm_evals']:.1f}x fewer model evals than finite differences "
            f"({r['scipy']['evals']} vs {r['lm'][0]['evals']}); LM forward passes counting JVPs: {s['lm_jvp_evals']}"
        )
    lines += ["", "issue targets (shaded_cylinder light-position problem):"]
    labels = {
        "lm_1e-3_in_30_steps": f"LM reaches {TARGET_ERROR:g} relative parameter error in <= {TARGET_STEPS} steps",
        "lm_10x_faster_than_adam": f"LM runs >= {TARGET_SPEEDUP:g}x faster than Adam to the same cost",
        "lm_10x_fewer_evals_than_fd": (
            f"LM needs >= {TARGET_EVAL_RATIO:g}x fewer model evaluations than the finite-difference fit"
        ),
    }
    for key, label in labels.items():
        t = summary["targets"][key]
        lines.append(f"  [{'HOLDS' if t['holds'] else 'FAILS'}] {label}: {t['measured']}")
    return "\n".join(lines)


def _short(values: dict) -> str:
    return (
        "{"
        + ", ".join(f"{k.split('.')[-1]}: {np.round(np.asarray(v, np.float64), 4).tolist()}" for k, v in values.items())
        + "}"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print the results as JSON instead of the table")
    parser.add_argument("--adam-steps", type=int, default=5000, help="Adam's step limit per learning rate (5000)")
    parser.add_argument(
        "--adam-budget",
        type=float,
        default=120.0,
        help="seconds for the whole Adam learning-rate sweep on one problem; over it, steps are capped "
        "and the full run extrapolated (120)",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=5,
        help="warm phongfit.fit calls (from the 2nd) whose median run time the ratios use (5)",
    )
    args = parser.parse_args(argv)

    header = machine()
    t_start = time.perf_counter()
    results = {}
    for problem in problems():
        log(f"{problem.name} ({problem.size}, {problem.residuals} residuals)")
        lm = run_lm(problem, args.repeats)
        log(f"  lm: {lm[0]['steps']} steps, cost {lm[0]['cost']:.3g}, error {lm[0]['error']:.2e}")
        fd = run_scipy(problem)
        log(f"  scipy: {fd['evals']} evals, cost {fd['cost']:.3g}, error {fd['error']:.2e}")
        adam, sweep = run_adam(problem, lm[0]["cost"], args.adam_steps, args.adam_budget)
        results[problem.name] = {
            "size": problem.size,
            "residuals": problem.residuals,
            "unknowns": int(sum(p.transform.size for p in problem.render_fn.model.parameters)),
            "free": problem.free,
            "truth": {k: v.tolist() for k, v in problem.truth.items()},
            "start": {k: v.tolist() for k, v in problem.start.items()},
            "lm": lm,
            "scipy": fd,
            "adam": adam,
            "adam_sweep": sweep,
        }
    summary = summarise(results)
    header["total_s"] = time.perf_counter() - t_start
    if args.json:
        print(json.dumps({"header": header, "results": results, **summary}, indent=2, default=float))
    else:
        print(table(header, results, summary))
        print(f"\ntotal wall time {header['total_s']:.0f} s")


if __name__ == "__main__":
    main()
