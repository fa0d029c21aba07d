"""The `phongfit` command: argument parsing and messages only; the work is the API's."""

import argparse
import contextlib
import os
import pathlib
import signal
import sys
import threading
import time
import warnings
from collections.abc import Sequence

from . import _checks, _writes
from ._errors import ArgumentError, SceneError

# Python arguments whose flag is not --argument-name
FLAGS = {"groups": "--group", "scenes": "--scene", "targets": "--target"}


@contextlib.contextmanager
def _warning_lines(command: str):
    """Python's warnings, while inside, as one line each on stderr."""
    with warnings.catch_warnings():
        warnings.showwarning = lambda message, *_: print(f"phongfit {command}: warning: {message}", file=sys.stderr)
        yield


def _render_to(scene, source: str, output: pathlib.Path, force: bool) -> None:
    from ._io import write_image
    from ._render import render

    camera = scene.camera
    lights = "; ".join(f"lights.{light.index}: {light.kind}, {light.frame} frame" for light in scene.lights)
    print(
        f"rendering {source or 'the built-in ShadedCylinder'}: {camera.width}x{camera.height}, "
        f"{len(scene.objects)} object(s), {len(scene.lights)} light(s)" + (f" ({lights})" if lights else ""),
        flush=True,
    )
    start = time.perf_counter()
    image = render(scene)
    written = write_image(output, image, force=force)
    print(f"wrote {written.resolve()} in {time.perf_counter() - start:.2f} s")


def _command_render(args) -> None:
    from ._scene import load_scene

    _render_to(load_scene(args.scene), args.scene, pathlib.Path(args.output), args.force)


DEMO_TRUTH = {"lights.0.position": [40.0, 80.0, 50.0], "objects.cylinder.material.shininess": 25.0}


def _command_demo(args) -> None:
    import numpy as np

    from . import fit
    from ._params import parametrize
    from ._scene import default_scene

    scene = default_scene()
    _render_to(scene, "", pathlib.Path(args.output), args.force)
    print(
        "\nfitting the light position and shininess to a render from hidden true values, "
        "starting from the scene's own values:",
        flush=True,
    )
    _, render_fn = parametrize(scene, list(DEMO_TRUTH))
    target = render_fn({k: np.asarray(v, np.float32) for k, v in DEMO_TRUTH.items()})
    result = fit(scene, np.asarray(target), list(DEMO_TRUTH), starts=1)
    print(result.report())
    print(f"\n{'parameter':<44} {'true':>24} {'recovered ± stderr':>48}")
    for path, truth in DEMO_TRUTH.items():
        print(f"{path:<44} {str(truth):>24} {result.estimate(path):>48}")


def _command_fit(args) -> int:
    import json

    from ._io import atomic_write_text, write_image
    from ._problems import is_problem_file, load_problem
    from ._render import render
    from ._scene import load_scene, save_scene

    problem = load_problem(args.scene) if is_problem_file(args.scene) else None
    more = [(mask, "image") for mask in args.mask if mask != "alpha"]
    if problem is not None:  # its views' scene files and targets are inputs too
        if args.mask or args.target_encoding:
            flag = "mask" if args.mask else "target_encoding"
            raise ArgumentError(flag, "", "a fitting problem's targets and how they are read come from its file")
        files = [(scene.source, "scene") for scene, _ in problem.views] + [(t, "image") for _, t in problem.views]
        more = [(str(path), kind) for path, kind in files if path]
    if more:  # main() checked the options' own files; again with these, that no output is one of them
        _check_files(args, more)
    _check_targets(args.target, args.mask)
    options = dict(_solve_options(args), verbose=sys.stdout.isatty(), history=bool(args.plot))
    if problem is not None:
        print(f"fitting problem {problem.name}: {problem.description}", flush=True)
        result = problem.solve(**options)
        first_target = problem.targets()[0] if args.plot else None
    else:
        if not args.free:
            raise ArgumentError("free", "", "name at least one parameter to fit, e.g. --free lights.0.position")
        scenes = [args.scene, *args.extra_scene]
        if len(args.target) != len(scenes):
            raise ArgumentError(
                "target", "", f"{len(args.target)} targets for {len(scenes)} scenes; give one --target per scene"
            )
        import phongfit

        print(f"fitting {', '.join(args.free)} to {', '.join(args.target)}", flush=True)
        with _warning_lines("fit"):
            result = phongfit.fit(
                [load_scene(s) for s in scenes], list(args.target), args.free, mask=args.mask or None, **options
            )
        first_target = args.target[0]
    print(result.report())
    failures = []
    if problem is not None:
        failures = problem.check(result)
        print("expected outcome: " + ("met" if not failures else "NOT met: " + "; ".join(failures)))
    outputs = [o for o in (args.output, args.plot, args.render, args.report) if o]
    if not result.converged and not args.write_unconverged:
        if outputs:
            print(
                f"not converged ({result.message}): wrote nothing; pass --write-unconverged to write the best "
                f"values found to {', '.join(outputs)}",
                file=sys.stderr,
            )
        return 1
    if args.output:
        print(f"wrote {save_scene(result.scene, args.output, force=args.force).resolve()}")
    if args.plot:
        print(f"wrote {result.plot(args.plot, first_target, force=args.force).resolve()}")
    if args.render:
        print(f"wrote {write_image(args.render, render(result.scene), force=args.force).resolve()}")
    if args.report:
        text = json.dumps(result.to_dict(), indent=2) + "\n"
        print(f"wrote {atomic_write_text(args.report, text, force=args.force).resolve()}")
    return 1 if not result.converged or failures else 0


def _solve_options(args) -> dict:
    """The fit options given by the flags of `_add_solve_options`."""
    options = dict(
        solver=args.solver, starts=args.starts, loss=args.loss, max_steps=args.max_steps, encoding=args.target_encoding
    )
    return {k: v for k, v in options.items() if v is not None}


def _command_fit_batch(args) -> int:
    from ._batch import run

    if not args.free:
        raise ArgumentError("free", "", "name at least one parameter to fit, e.g. --free lights.0.position")
    return run(
        args.manifest, args.output, args.free, _solve_options(args), args.batch_size, args.workers, args.scheduler
    )


def _check_targets(targets: list[str], masks: list[str]) -> None:
    """Refuse, before any work, a lossy target, and a --mask that is not an image of its target's
    size (or 'alpha' for a target without one), or not one per target."""
    from ._io import lossless_header, read_header

    if masks and len(masks) != len(targets):
        raise ArgumentError(
            "mask", "", f"{len(masks)} masks for {len(targets)} targets; give one per --target, in order"
        )
    for target, mask in zip(targets, masks or [None] * len(targets)):
        header = lossless_header(target)
        if mask == "alpha" and header.alpha < 0:
            raise ArgumentError("mask", "alpha", f"{target} has no alpha channel")
        if mask not in (None, "alpha"):
            size = read_header(mask)
            if (size.width, size.height) != (header.width, header.height):
                raise SceneError(
                    mask, "", f"is {size.width}x{size.height}; its target {target} is {header.width}x{header.height}"
                )


def _command_check_grads(args) -> int:
    from ._gradcheck import check_gradients

    print(
        f"checking d(projected image)/d(value) for {', '.join(args.free)} in {args.scene}: forward-mode "
        "autodiff against central differences, float64",
        flush=True,
    )
    checks = check_gradients(args.scene, args.free, step=args.step, tolerance=args.tolerance)
    print(f"\n{'parameter':<44} {'component':>9} {'analytic':>16} {'numeric':>16} {'rel. error':>10}")
    for c in checks:
        mark = "  <-- over tolerance" if c.flagged else ""
        print(f"{c.path:<44} {c.component:>9} {c.analytic:>16.9e} {c.numeric:>16.9e} {c.relative_error:>10.2e}{mark}")
    flagged = sum(c.flagged for c in checks)
    print(f"\n{flagged} of {len(checks)} components over the tolerance {args.tolerance:g}")
    return 1 if flagged else 0


def _command_sensitivity(args) -> None:
    from ._scene import load_scene
    from ._sensitivity import sensitivity

    result = sensitivity(load_scene(args.scene), args.free or None)
    print(
        f"d(image)/d(value) for {len(result.labels)} components of {args.scene}, forward mode; effect = "
        "scale x mean |dR|+|dG|+|dB| per pixel, in the highlight "
        f"({int(result.highlight.sum())} px) and elsewhere on the objects ({int(result.elsewhere.sum())} px)"
    )
    print(f"\n{'value':<44} {'scale':>9} {'highlight':>10} {'elsewhere':>10} {'share in highlight':>19}")
    for label, e in result.effects.items():
        print(
            f"{label:<44} {e['scale']:>9.3g} {e['highlight']:>10.4g} {e['elsewhere']:>10.4g} "
            f"{e['highlight_share']:>19.2f}"
        )
    print(f"wrote {result.plot(args.output, force=args.force).resolve()}")
    if args.json:
        print(f"wrote {result.write_json(args.json, force=args.force).resolve()}")


def _command_bench(args) -> None:
    from .tools.bench import main as bench

    bench(args.quick, args.json, args.force)


def _command_explain(args) -> None:
    import json

    from ._explain import explain, format_explanations

    with _warning_lines("explain"):
        explanations = explain(args.scene, args.target, groups=args.group or None, encoding=args.target_encoding)
    if args.json:
        print(json.dumps([e.to_dict() for e in explanations], indent=2))
    else:
        print(f"what changed between {args.scene} and {args.target}:")
        print(format_explanations(explanations))


def _command_quiz(args) -> int:
    import json

    from .tools.quiz import format_answers, quiz

    answers = quiz(args.scene)
    print(json.dumps([a.to_dict() for a in answers], indent=2) if args.json else format_answers(answers))
    return 0 if all(a.ok for a in answers) else 1


def _command_lab(args) -> int:
    import secrets
    import socket
    import webbrowser

    import uvicorn

    from ._scene import default_scene, load_scene
    from .tools.lab.server import make_app

    scene = load_scene(args.scene) if args.scene else default_scene()
    token = None if args.host in ("127.0.0.1", "localhost", "::1") else secrets.token_urlsafe(24)
    listener = socket.socket(socket.AF_INET6 if ":" in args.host else socket.AF_INET)
    try:
        listener.bind((args.host, args.port))
        listener.listen()  # a browser opened at once waits in the backlog until uvicorn serves
    except OSError as error:
        raise ArgumentError(
            "port",
            "",
            f"cannot listen on {args.host}:{args.port} ({error.strerror}); choose another --port, or 0 for a free one",
        ) from None
    port = listener.getsockname()[1]
    host = f"[{args.host}]" if ":" in args.host else args.host
    url = f"http://{host}:{port}/" + (f"?token={token}" if token else "")
    print(url, flush=True)
    print(f"serving {args.scene or 'the built-in ShadedCylinder'}; Ctrl-C stops", flush=True)
    if not args.no_browser:
        webbrowser.open(url)
    server = uvicorn.Server(uvicorn.Config(make_app(scene, token, host=args.host), log_level="warning"))
    server.run(sockets=[listener])
    print("phongfit lab: stopped")
    return 0


def _at_least_one(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1; got {text!r}")
    return int(text)


IMAGES = "OUT ends in .png (8-bit), .exr, .tif or .hdr (float)"


def _add_render(commands) -> None:
    render = commands.add_parser(
        "render",
        help="render a scene file to an image",
        description="Render a scene file (.toml or .json) to an image. " + IMAGES + ".",
    )
    render.add_argument("scene", metavar="SCENE", help="scene file, .toml or .json")
    render.add_argument("-o", "--output", required=True, metavar="OUT", help="image to write")
    render.add_argument("--force", action="store_true", help="replace OUT if it exists")
    render.set_defaults(run=_command_render, inputs={"scene": "scene"}, outputs={"output": "image"})


def _add_demo(commands) -> None:
    demo = commands.add_parser(
        "demo",
        help="render the built-in ShadedCylinder and fit its light",
        description="Render the lecture's ShadedCylinder to an image and say where, then fit its "
        "light position and shininess to a render made from hidden true values. " + IMAGES + ".",
    )
    demo.add_argument(
        "-o",
        "--output",
        default="shaded_cylinder.png",
        metavar="OUT",
        help="image to write (default: shaded_cylinder.png)",
    )
    demo.add_argument("--force", action="store_true", help="replace OUT if it exists")
    demo.set_defaults(run=_command_demo, inputs={}, outputs={"output": "image"})


def _add_fit(commands) -> None:
    fit = commands.add_parser(
        "fit",
        help="fit lights and materials to target images",
        description="Fit the --free values of SCENE to --target (one per scene; more views with --scene and "
        "--target), or run a fitting problem file (fitting/*.toml) with its synthesised targets.",
    )
    fit.add_argument("scene", metavar="SCENE", help="scene file (.toml/.json), or a fitting problem (.toml)")
    fit.add_argument("--target", action="append", default=[], metavar="IMG", help="target image, one per scene")
    fit.add_argument(
        "--scene",
        dest="extra_scene",
        action="append",
        default=[],
        metavar="SCENE2",
        help="another view's scene, sharing the free values",
    )
    _add_solve_options(fit)
    fit.add_argument(
        "--mask",
        action="append",
        default=[],
        metavar="MASK",
        help="pixels to fit in a --target: an image, non-zero where fitted, of its size, or 'alpha' (its alpha "
        "channel); one per --target, in order (default: the pixels an object covers)",
    )
    fit.add_argument("-o", "--output", metavar="FITTED", help="write the fitted scene (.toml or .json)")
    fit.add_argument("--report", metavar="REPORT.json", help="write the result as JSON")
    fit.add_argument("--plot", metavar="FIT.png", help="write target, fit, residual and cost per step")
    fit.add_argument(
        "--render", metavar="FITTED.png", help="write the fitted scene's render (.png, .exr, .tif or .hdr)"
    )
    fit.add_argument("--force", action="store_true", help="replace outputs that exist")
    fit.add_argument(
        "--write-unconverged",
        action="store_true",
        help="write the outputs even when the solver did not converge (exit status 1 all the same)",
    )
    fit.set_defaults(
        run=_command_fit,
        inputs={"scene": "scene", "extra_scene": "scene", "target": "image"},
        outputs={"output": "scene", "report": "json", "plot": "plot", "render": "image"},
    )


def _add_solve_options(parser) -> None:
    """The free values and the solve's options, as `fit` and `fit-batch` take them."""
    parser.add_argument(
        "--free",
        nargs="+",
        default=[],
        metavar="PATH",
        help="values to fit, e.g. lights.0.position objects.0.material.shininess",
    )
    # the names, not the choices of phongfit._fit's tables: that import is the heavy one (the API refuses others)
    parser.add_argument(
        "--solver", metavar="NAME", help="lm (Levenberg-Marquardt, the default), dogleg, gauss-newton or bfgs"
    )
    parser.add_argument(
        "--starts", type=_at_least_one, help="multi-start count (default: 8 with a light position free, else 1)"
    )
    parser.add_argument(
        "--loss", metavar="NAME", help="robust loss for targets with outliers: huber or cauchy (default: linear)"
    )
    parser.add_argument("--max-steps", type=_at_least_one, help="solver step limit (default: 100)")
    parser.add_argument(
        "--target-encoding",
        metavar="ENCODING",
        help="linear: compare the targets as they are (GL's and phongfit's files); srgb: decode them through the "
        "sRGB curve first (a camera's or a physically based renderer's PNG). Default: linear",
    )


def _add_fit_batch(commands) -> None:
    batch = commands.add_parser(
        "fit-batch",
        help="fit the --free values of each row of a manifest, resumably, here or on a Dask cluster",
        description="Fit the --free values of each row of MANIFEST (.csv with a header, or .jsonl: scene, target, "
        "and optionally mask and view, a JSON object of camera keys; relative names are the manifest's folder's) "
        "and append a JSON line per row to OUT as it is done: values, stderr, converged, cost, time, or an error. "
        "A re-run fits only the rows OUT does not have. Rows of one scene and view are fitted --batch-size at a "
        "time by fit_many, in this process, on a Dask LocalCluster of --workers processes, or on the Dask "
        "cluster whose scheduler is at --scheduler.",
    )
    batch.add_argument("manifest", metavar="MANIFEST", help="the rows to fit, .csv or .jsonl")
    batch.add_argument("-o", "--output", required=True, metavar="OUT", help="results to append to (.jsonl)")
    _add_solve_options(batch)
    batch.add_argument(
        "--batch-size", type=_at_least_one, default=16, help="fits solved together in one task (default: 16)"
    )
    where = batch.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_at_least_one, metavar="N", help="start a Dask LocalCluster of N processes")
    where.add_argument("--scheduler", metavar="ADDRESS", help="use a running Dask cluster, e.g. tcp://HOST:8786")
    batch.set_defaults(run=_command_fit_batch, inputs={"manifest": "manifest"}, outputs={"output": "results"})


def _add_explain(commands) -> None:
    explain = commands.add_parser(
        "explain",
        help="say which one group of lighting values turns SCENE's render into TARGET",
        description="Fit each candidate group of values alone (a light's position, colours, attenuation, spot, frame; "
        "a material's colours, shininess; the light-model ambient), rank them by BIC, and print the best as GL "
        "calls with the runners-up, or say that no group explains the difference.",
    )
    explain.add_argument("scene", metavar="SCENE", help="scene file, .toml or .json")
    explain.add_argument("target", metavar="TARGET", help="target image (.png 8-bit, .exr/.tif/.hdr float)")
    explain.add_argument(
        "--group",
        action="append",
        metavar="NAME",
        help='restrict to a candidate group, e.g. "lights.0 position" (repeatable)',
    )
    explain.add_argument(
        "--target-encoding",
        metavar="ENCODING",
        default="linear",
        help="how TARGET holds its colours, linear or srgb, as for phongfit fit (default: linear)",
    )
    explain.add_argument("--json", action="store_true", help="print the explanations as JSON")
    explain.set_defaults(run=_command_explain, inputs={"scene": "scene", "target": "image"}, outputs={})


def _add_quiz(commands) -> None:
    quiz = commands.add_parser(
        "quiz",
        help="answer the lecture's quiz on the ShadedCylinder (or --scene) by computation",
        description="Answer the lecture's questions (what changes the highlight; which frame the light is in; when "
        "normals need M^-T) by inverse solves and the evaluator, on the ShadedCylinder or on --scene; exit 1 if an "
        "answer is not the expected one. A question the scene lacks something for (a light, a specular highlight) "
        "says so as its answer.",
    )
    quiz.add_argument("--scene", metavar="SCENE", help="ask the questions of this scene file (.toml or .json)")
    quiz.add_argument("--json", action="store_true", help="print the answers as JSON")
    quiz.set_defaults(run=_command_quiz, inputs={"scene": "scene"}, outputs={})


def _add_check_grads(commands) -> None:
    check = commands.add_parser(
        "check-grads",
        help="check the image's derivatives against finite differences",
        description="For each component of the --free values of SCENE, compare the derivative of a fixed random "
        "projection of the image by forward-mode autodiff with central finite differences, in float64, as Ceres' "
        "GradientChecker does. Exit status 1 if any relative error is over --tolerance (a value on a kink of GL's "
        "equation, where a vertex sits on n.L = 0 or on the spot cone's edge, has no derivative there and is "
        "flagged too), 2 on bad input.",
    )
    check.add_argument("scene", metavar="SCENE", help="scene file, .toml or .json")
    check.add_argument(
        "--free",
        nargs="+",
        default=[],
        metavar="PATH",
        help="values to check, e.g. lights.0.position objects.0.material.shininess",
    )
    check.add_argument(
        "--tolerance", type=float, default=1e-6, metavar="T", help="largest relative error accepted (default: 1e-6)"
    )
    check.add_argument(
        "--step",
        type=float,
        metavar="H",
        help="finite-difference step relative to each value's scale (default: eps^(1/3) = 6.1e-6)",
    )
    check.set_defaults(run=_command_check_grads, inputs={"scene": "scene"}, outputs={})


def _add_sensitivity(commands) -> None:
    sens = commands.add_parser(
        "sensitivity",
        help="show what each lighting value does to the image",
        description="For each component of the --free values of SCENE (default: every light's position, colours, "
        "attenuation and spot, every material's colours and shininess, and the light-model ambient), the image "
        "d(image)/d(value) by forward-mode autodiff, as a labelled grid of R+G+B derivatives times each value's "
        "typical scale in a diverging colour map (-o, .png), and each value's effect inside the specular highlight "
        "and elsewhere on the objects (--json).",
    )
    sens.add_argument("scene", metavar="SCENE", help="scene file, .toml or .json")
    sens.add_argument(
        "--free",
        nargs="+",
        default=[],
        metavar="PATH",
        help="values to differentiate by (default: all of them), e.g. objects.0.material.shininess",
    )
    sens.add_argument("-o", "--output", required=True, metavar="GRID.png", help="the grid of derivative images")
    sens.add_argument("--json", metavar="EFFECTS.json", help="write each value's effects as JSON")
    sens.add_argument("--force", action="store_true", help="replace outputs that exist")
    sens.set_defaults(run=_command_sensitivity, inputs={"scene": "scene"}, outputs={"output": "plot", "json": "json"})


def _add_bench(commands) -> None:
    bench = commands.add_parser(
        "bench",
        help="measure phongfit's speed against NumPy and Mesa's llvmpipe",
        description="Measure, side by side in one run, forward lighting throughput against a NumPy implementation "
        "of the same equation and against Mesa's llvmpipe (through OSMesa, when PyOpenGL and libOSMesa are "
        "present), derivative costs, image formation, compile times, fits against scipy, memory and batched "
        "fitting, and print the ratios and issue 6's targets. A few minutes; --quick: seconds.",
    )
    bench.add_argument("--json", metavar="OUT.json", help="also write the measurements as JSON")
    bench.add_argument("--quick", action="store_true", help="a small subset, in seconds")
    bench.add_argument("--force", action="store_true", help="replace OUT.json if it exists")
    bench.set_defaults(run=_command_bench, inputs={}, outputs={"json": "json"})


class _Version(argparse.Action):
    """--version: the installed package's version, looked up only when asked for."""

    def __call__(self, parser, namespace, values, option_string=None):
        from importlib.metadata import version

        print(f"phongfit {version('phongfit')}")
        parser.exit()


def _add_lab(commands) -> None:
    lab = commands.add_parser(
        "lab",
        help="the lighting lab: every GL value of a scene at hand in a web page",
        description="Serve a local web page with SCENE (default: the built-in ShadedCylinder) rendered by phongfit: "
        "a control for every GL value, a trackball, the GL code, sensitivity maps, fits and explain. Prints the "
        "page's URL first and opens it in the browser. With a --host other than 127.0.0.1 the URL carries a random "
        "token, and requests without it are refused.",
    )
    lab.add_argument("scene", nargs="?", metavar="SCENE", help="scene file, .toml or .json")
    lab.add_argument("--port", type=int, default=8765, help="port to listen on (default: 8765; 0: a free one)")
    lab.add_argument("--host", default="127.0.0.1", help="address to listen on (default: 127.0.0.1)")
    lab.add_argument("--no-browser", action="store_true", help="do not open the page in a browser")
    lab.set_defaults(run=_command_lab, inputs={"scene": "scene"}, outputs={})


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="phongfit",
        description="OpenGL's fixed-function lighting, exact and differentiable: render scenes "
        "and fit lights and materials to images.",
    )
    parser.add_argument("--version", action=_Version, nargs=0, help="print phongfit's version and exit")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (
        _add_render,
        _add_demo,
        _add_fit,
        _add_fit_batch,
        _add_explain,
        _add_quiz,
        _add_check_grads,
        _add_sensitivity,
        _add_bench,
        _add_lab,
    ):
        add(commands)
    return parser


def _check_files(args, more_inputs: Sequence[tuple[str, str]] = ()) -> None:
    """Refuse, before any work, the files the options name (the command's `inputs` and `outputs`,
    option: kind), and `more_inputs`, as `_checks.check` does."""

    def named(kinds: dict[str, str]) -> list[tuple[str, str]]:
        values = {option: getattr(args, option) for option in kinds}
        return [
            (str(path), kind)
            for option, kind in kinds.items()
            for path in (values[option] if isinstance(values[option], list) else [values[option]])
            if path
        ]

    _checks.check([*named(args.inputs), *more_inputs], named(args.outputs), getattr(args, "force", False))


def _interrupted(command: str, written: list[str]) -> str:
    done = f"wrote only {', '.join(written)}, each whole" if written else "nothing was written"
    return f"phongfit{' ' + command if command else ''}: interrupted; {done}"


def _exit_on_interrupt(state: dict) -> None:
    """From now on a Ctrl-C (SIGINT) ends the process at once, exit status 130, from a thread: the
    main thread may be inside a compiled computation or a callback from one, where an exception
    cannot unwind safely. Each output is then its old file or its new one, whole (renames are
    atomic), and the temporary file of a write in progress is removed."""
    wakeup, woken = os.pipe()
    os.set_blocking(woken, False)
    signal.set_wakeup_fd(woken)
    signal.signal(signal.SIGINT, lambda signum, frame: None)

    def wait() -> None:
        while os.read(wakeup, 1)[0] != signal.SIGINT:  # the wakeup fd receives each signal's number
            pass
        _writes.stop()
        try:
            sys.stdout.flush()
        finally:
            os.write(2, (_interrupted(state["command"], state["written"]) + "\n").encode())
            os._exit(130)

    threading.Thread(target=wait, name="phongfit: Ctrl-C", daemon=True).start()


def _run(argv: list[str] | None, state: dict) -> int:
    args = _parser().parse_args(argv)
    state["command"] = args.command
    try:
        _check_files(args)
        from ._compilation_cache import enable_compilation_cache

        enable_compilation_cache()  # $PHONGFIT_CACHE_DIR, or the user's cache folder; off with PHONGFIT_CACHE_DIR=off
        status = args.run(args)
    except (SceneError, FileExistsError, OSError) as error:
        message = error.with_flag(FLAGS) if isinstance(error, ArgumentError) else error
        print(f"phongfit {args.command}: error: {message}", file=sys.stderr)
        return 2
    return status or 0


def main(argv: list[str] | None = None) -> int:
    """`phongfit ARGV`: its exit status. With `argv` None (this process's own command line), a
    Ctrl-C at any moment ends the process at once with exit status 130 (docs/errors.md)."""
    state = {"command": "", "written": []}
    try:
        if argv is None:
            _exit_on_interrupt(state)
        with _writes.recorded() as state["written"]:
            return _run(argv, state)
    except KeyboardInterrupt:
        print(_interrupted(state["command"], state["written"]), file=sys.stderr)
        return 130
    finally:
        if argv is None:  # the work is done: what is left is the interpreter's exit
            signal.signal(signal.SIGINT, signal.SIG_IGN)


if __name__ == "__main__":
    sys.exit(main())
