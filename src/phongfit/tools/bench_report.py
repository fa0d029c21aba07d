"""`phongfit bench`'s report: the measurements laid out as tables, and the speed targets, each
with the ratio measured and whether it is met."""

from .bench_common import SPOT_GOAL


def targets(results: dict) -> list[dict]:
    """The speed targets that this run measured: [{"target", "measured", "met"}]."""
    out = []

    def add(target, measured, met):
        out.append({"target": target, "measured": measured, "met": bool(met)})

    _evaluator_targets(results, add)
    if not isinstance(results["fit"], str):
        _fit_targets(results, add)
    return out


def _evaluator_targets(results: dict, add) -> None:
    big = max(results["forward"], key=lambda r: (r["V"], r["L"]))
    where = f"V={big['V']:.0e}, L={big['L']}"
    if "vs_gl" in big:
        add(f">= 2x llvmpipe ({where})", f"{big['vs_gl']:.2f}x", big["vs_gl"] >= 2)
    add(f">= 20x NumPy ({where})", f"{big['vs_numpy']:.1f}x", big["vs_numpy"] >= 20)
    for r in results["big_mesh"]:
        where = f"{r['size']}² grid, V={r['V']}, L={r['L']}"
        add(
            f"image <= 1.5x its vertices' lighting ({where})",
            f"{r['image_vs_lighting']:.2f}x",
            r["image_vs_lighting"] <= 1.5,
        )
        for name in ("forward", "jvp", "vjp", "jacfwd"):
            if f"render_fn_{name}_vs_lighting" in r:
                ratio = r[f"render_fn_{name}_vs_lighting"]
                add(
                    f"render_fn {name} <= 1.5x the lighting's ({where}, P={r['params']})", f"{ratio:.2f}x", ratio <= 1.5
                )
        if "vs_gl" in r:
            add(f">= 2x llvmpipe drawing the lit triangles ({where})", f"{r['vs_gl']:.2f}x", r["vs_gl"] >= 2)
    d = results["derivatives"][0]
    add(f"JVP <= 2x forward (P={d['P']})", f"{d['jvp_vs_forward']:.2f}x", d["jvp_vs_forward"] <= 2)
    add(f"VJP <= 3x forward (P={d['P']})", f"{d['vjp_vs_forward']:.2f}x", d["vjp_vs_forward"] <= 3)


def _fit_targets(results: dict, add) -> None:
    f = results["fit"]
    add(
        f"default fit ({f['default_starts']} starts) <= 1.5x one start, warm",
        f"{f['default_vs_single']:.2f}x",
        f["default_vs_single"] <= 1.5,
    )
    if "vs_scipy" in f:
        add(f">= 10x scipy 2-point least_squares ({f['size']}²)", f"{f['vs_scipy']:.1f}x", f["vs_scipy"] >= 10)
    add(
        "no re-compilation between fits of one structure",
        f"{f['second_fit_compilations']} compilations",
        f["second_fit_compilations"] == 0,
    )
    if isinstance(results["compile"], dict):
        cold, warm = results["compile"]["cold"]["total_s"], results["compile"]["warm"]["total_s"]
        add("<= 5 s cold, imports and compilation included", f"{cold:.1f} s", cold <= 5)
        add("<= 1.5 s cold with the persistent cache warm", f"{warm:.1f} s", warm <= 1.5)
    c = results.get("command")
    if isinstance(c, dict):
        add(f"phongfit fit (default options, {c['size']}²) <= 4 s cold", f"{c['cold_s']:.1f} s", c["cold_s"] <= 4)
        add(
            f"phongfit fit (default options, {c['size']}²) <= 2 s, caches warm",
            f"{c['warm_s']:.1f} s",
            c["warm_s"] <= 2,
        )
        first = c["import_s"] + c["first_use_s"]
        add("import phongfit and its first use <= 1 s", f"{first:.2f} s", first <= 1)
    s = results.get("spot")
    if isinstance(s, dict):
        size = f"{s['size'][0]}×{s['size'][1]}"
        add(
            f"phongfit fit of a spot's cutoff and three other values ({size}, 8-bit PNG) <= {SPOT_GOAL}x I cold",
            f"{s['cold_vs_import']:.1f}x I ({s['cold_s']:.1f} s, I = {s['import_s']:.2f} s)",
            s["cold_vs_import"] <= SPOT_GOAL,
        )
    if isinstance(results["memory"], dict):
        add(
            "peak memory of a 1024² fit <= 2 GB",
            f"{results['memory']['fit_mib']:.0f} MiB",
            results["memory"]["fit_mib"] * 2**20 <= 2e9,
        )
    if isinstance(results["batched"], dict) and "speedup" in results["batched"]:
        b = results["batched"]
        add(f">= 10x a loop for {b['fits']} small fits", f"{b['speedup']:.1f}x", b["speedup"] >= 10)
    e = results["exponents"]["time_vs_vertex_lights"]
    add("cost linear in V·L (exponent ~1)", f"{e:.2f}", 0.8 <= e <= 1.2)


def report(results: dict) -> str:
    """The run's measurements as text: a table per kind of row, then the targets."""
    m = results["machine"]
    lines = [
        f"phongfit bench{' --quick' if results['quick'] else ''}: {m['date']}",
        (
            f"machine: {m['cpu']}, nproc {m['nproc']}; jax {m['jax']} ({m['backend']}: {', '.join(m['devices'])}); "
            f"GL: {m['gl']}"
        ),
        "",
        *_forward_lines(results["forward"]),
        *_image_lines(results),
        "",
        *(_fit_lines(results["fit"]) if isinstance(results["fit"], dict) else [f"fit: {results['fit']}"]),
        *_process_lines(results),
        *_exponent_lines(results["exponents"]),
        "",
        "targets:",
    ]
    lines += [f"  [{'met' if t['met'] else 'NOT met'}] {t['target']}: {t['measured']}" for t in results["targets"]]
    return "\n".join(lines)


def _forward_lines(forward: list[dict]) -> list[str]:
    lines = [
        "forward lighting, M vertex-lights/s (best of repeats); ratios phongfit / other; max |diff| vs phongfit",
        (
            f"{'V':>8} {'L':>2} {'phongfit':>9} {'NumPy':>8} {'llvmpipe':>9} {'x NumPy':>8} {'x GL':>6} "
            f"{'diff NumPy':>10} {'diff GL':>8}"
        ),
    ]
    for r in forward:
        gl = lambda k, fmt, r=r: format(r[k], fmt) if k in r else "-"
        lines.append(
            f"{r['V']:>8.0e} {r['L']:>2} {r['phongfit_vertex_lights_per_s'] / 1e6:>9.1f} "
            f"{r['numpy_vertex_lights_per_s'] / 1e6:>8.1f} "
            f"{r['gl_vertex_lights_per_s'] / 1e6 if 'gl_s' in r else float('nan'):>9.1f} "
            f"{r['vs_numpy']:>8.1f} {gl('vs_gl', '.2f'):>6} {r['numpy_max_diff']:>10.1e} {gl('gl_max_diff', '.1e'):>8}"
        )
    if any("gl" in r for r in forward):
        lines.append(f"  llvmpipe {forward[0].get('gl')}")
    return lines


def _image_lines(results: dict) -> list[str]:
    lines = ["", "derivatives through parametrize's render_fn (ShadedCylinder), time relative to one forward pass"]
    for r in results["derivatives"]:
        lines.append(
            f"  {r['size']}², P={r['P']:>2}: forward {r['forward_s'] * 1e3:.2f} ms; JVP {r['jvp_vs_forward']:.2f}x, "
            f"VJP {r['vjp_vs_forward']:.2f}x, jacfwd {r['jacfwd_vs_forward']:.2f}x"
        )
    lines += ["", "image formation (ShadedCylinder): prepare = visibility, once; evaluation = shading + gather"]
    for r in results["images"]:
        lines.append(
            f"  {r['size']:>4}²: prepare {r['prepare_s'] * 1e3:8.1f} ms; evaluation {r['evaluate_s'] * 1e3:7.3f} ms "
            f"(vertex shading {r['shade_vertices_s'] * 1e3:.3f} ms, gather {r['gather_s'] * 1e3:.3f} ms)"
        )
    lines += [
        "",
        "a big mesh's image (a grid, one vertex per pixel): time, and relative to its vertices' lighting alone",
    ]
    for r in results["big_mesh"]:
        ratios = ", ".join(
            f"{name} {r[f'render_fn_{name}_vs_lighting']:.2f}x"
            for name in ("forward", "jvp", "vjp", "jacfwd")
            if f"render_fn_{name}_vs_lighting" in r
        )
        gl = (
            f"; llvmpipe {r['gl_s'] * 1e3:.1f} ms ({r['vs_gl']:.2f}x, max |diff| {r['gl_max_diff_8bit']}/255)"
            if "gl_s" in r
            else f"; llvmpipe {r['gl']}"
        )
        lines.append(
            f"  {r['size']:>4}² (V={r['V']}, L={r['L']}): image {r['image_s'] * 1e3:.2f} ms "
            f"({r['image_vs_lighting']:.2f}x); render_fn, P={r['params']}: {ratios}{gl}"
        )
    return lines


def _process_lines(results: dict) -> list[str]:
    """The rows measured in fresh processes: compile times, the command, memory, batching."""
    lines = []
    c = results["compile"]
    if isinstance(c, dict):
        lines.append(
            f"  fresh process, whole fit at {c['size']}² from a scene file and an EXR target: "
            f"cold {_cold_line(c['cold'])}; persistent cache warm {_cold_line(c['warm'])}"
        )
    else:
        lines.append(f"  compile times: {c}")
    c = results.get("command")
    if isinstance(c, dict):
        lines.append(
            f"  phongfit fit SCENE --target PNG --free ... at {c['size']}² (default options), fresh processes: "
            f"cold {c['cold_s']:.2f} s, caches warm {c['warm_s']:.2f} s; import phongfit {c['import_s']:.3f} s, "
            f"its first use (JAX, equinox, optimistix) {c['first_use_s']:.2f} s"
        )
    s = results.get("spot")
    if isinstance(s, dict):
        lines.append(
            f"  phongfit fit, torus over a floor at {s['size'][0]}×{s['size'][1]}, 8-bit PNG, "
            f"--free {' '.join(s['free'])}; "
            f"fresh processes, I (import jax, equinox, optimistix) {s['import_s']:.2f} s first: "
            f"cold {s['cold_s']:.2f} s ({s['cold_vs_import']:.1f}x I), caches warm {s['warm_s']:.2f} s "
            f"({s['warm_vs_import']:.1f}x I); {s['cold_report']}"
        )
    elif s is not None:
        lines.append(f"  spot fit: {s}")
    mem = results["memory"]
    lines.append(
        f"  memory of a {mem['size']}² fit: {mem['fit_mib']:.0f} MiB ({mem['how']}; peak {mem['peak_mib']:.0f} MiB)"
        if isinstance(mem, dict)
        else f"  memory: {mem}"
    )
    b = results["batched"]
    if isinstance(b, dict) and "speedup" in b:
        lines.append(
            f"  batched: {b['fits']} fits at {b['size']}², fit_many {b['fit_many_s']:.2f} s vs a loop of fit "
            f"{b['loop_s']:.2f} s: {b['speedup']:.1f}x (max relative difference {b['max_relative_difference']:.1e})"
        )
    else:
        lines.append(f"  batched: {b if isinstance(b, str) else b['status']}")
    return lines


def _exponent_lines(e: dict) -> list[str]:
    return [
        "",
        (
            f"exponents (log-log fit): forward time ~ (V·L)^{e['time_vs_vertex_lights']:.2f} (the two largest V); "
            f"evaluation ~ pixels^{e['evaluation_vs_pixels']:.2f}, gather ~ pixels^{e['gather_vs_pixels']:.2f} "
            "(the sizes from a sixteenth of the largest's pixels up)"
        ),
    ]


def _cold_line(child: dict) -> str:
    rest = child["fit_s"] - child["compile_s"] - child["run_s"]
    return (
        f"{child['total_s']:.2f} s (imports {child['import_s']:.2f} s, solve compile {child['compile_s']:.2f} s, "
        f"solve {child['run_s']:.2f} s, the rest of the fit {rest:.2f} s)"
    )


def _fit_lines(f: dict) -> list[str]:
    lines = [
        f"fit: ShadedCylinder light position + shininess at {f['size']}², one start",
        (
            f"  phongfit.fit: {f['steps']} steps, {f['run_s'] * 1e3:.1f} ms after a {f['compile_s']:.2f} s compile; "
            f"relative error {f['error']:.1e}; a second fit compiled {f['second_fit_compilations']} times "
            f"({f['second_fit_compile_s'] * 1e3:.0f} ms of set-up)"
        ),
        (
            f"  default fit, {f['default_starts']} starts explored on a coarse grid of the pixels: "
            f"{f['default_s'] * 1e3:.1f} ms ({f['default_vs_single']:.2f}x one start), "
            f"relative error {f['default_error']:.1e}"
        ),
    ]
    if "vs_scipy" in f:
        lines.append(
            f"  scipy least_squares 2-point: {f['scipy_evals']} renders, {f['scipy_s'] * 1e3:.0f} ms, "
            f"relative error {f['scipy_error']:.1e}: phongfit {f['vs_scipy']:.1f}x faster"
        )
    else:
        lines.append(f"  scipy: {f['scipy']}")
    return lines
