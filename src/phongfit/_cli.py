"""The `phongfit` command: argument parsing and messages only; the work is the API's."""

import argparse
import pathlib
import sys
import time

from ._errors import SceneError


def _render_to(scene, source: str, output: pathlib.Path, force: bool) -> None:
    from ._io import write_image
    from ._render import render

    if source and output.resolve() == pathlib.Path(source).resolve():
        raise FileExistsError(f"{output}: is the input scene file; choose another output")
    if output.exists() and not force:
        raise FileExistsError(f"{output}: exists; pass --force to replace it")
    camera = scene.camera
    print(f"rendering {source or 'the built-in ShadedCylinder'}: {camera.width}x{camera.height}, "
          f"{len(scene.objects)} object(s), {len(scene.lights)} light(s)", flush=True)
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

    from ._fit import fit
    from ._params import parametrize
    from ._scene import default_scene

    scene = default_scene()
    _render_to(scene, "", pathlib.Path(args.output), args.force)
    print("\nfitting the light position and shininess to a render from hidden true values, "
          "starting from the scene's own values:", flush=True)
    _, render_fn = parametrize(scene, list(DEMO_TRUTH))
    target = render_fn({k: np.asarray(v, np.float32) for k, v in DEMO_TRUTH.items()})
    result = fit(scene, np.asarray(target), list(DEMO_TRUTH), starts=1)
    print(result.report())
    print(f"\n{'parameter':<44} {'true':>24} {'recovered':>24}")
    for path, truth in DEMO_TRUTH.items():
        recovered = result.values[path]
        print(f"{path:<44} {str(truth):>24} {np.array2string(np.asarray(recovered), precision=4):>24}")


def _command_fit(args) -> None:
    import json

    from ._io import atomic_write_text
    from ._problems import is_problem_file, load_problem
    from ._scene import load_scene
    from ._write import save_scene

    inputs = [pathlib.Path(args.scene), *map(pathlib.Path, args.extra_scene), *map(pathlib.Path, args.target)]
    for output in filter(None, (args.output, args.report, args.plot)):
        if any(pathlib.Path(output).resolve() == p.resolve() for p in inputs):
            raise FileExistsError(f"{output}: is an input; choose another output")
        if pathlib.Path(output).exists() and not args.force:
            raise FileExistsError(f"{output}: exists; pass --force to replace it")
    options = dict(solver=args.solver, starts=args.starts, loss=args.loss, max_steps=args.max_steps,
                   verbose=sys.stdout.isatty(), history=bool(args.plot))
    options = {k: v for k, v in options.items() if v is not None}
    problem = None
    if is_problem_file(args.scene):
        problem = load_problem(args.scene)
        print(f"fitting problem {problem.name}: {problem.description}", flush=True)
        result = problem.solve(**options)
        first_target = problem.targets()[0]
    else:
        if not args.free:
            raise SceneError("--free", "", "name at least one parameter to fit, e.g. --free lights.0.position")
        scenes = [args.scene, *args.extra_scene]
        if len(args.target) != len(scenes):
            raise SceneError("--target", "", f"{len(args.target)} targets for {len(scenes)} scenes; give one --target per scene")
        from ._fit import fit

        print(f"fitting {', '.join(args.free)} to {', '.join(args.target)}", flush=True)
        result = fit([load_scene(s) for s in scenes], list(args.target), args.free, **options)
        first_target = args.target[0]
    print(result.report())
    if problem is not None:
        failures = problem.check(result)
        print("expected outcome: " + ("met" if not failures else "NOT met: " + "; ".join(failures)))
    if args.output:
        print(f"wrote {save_scene(result.scene, args.output, force=args.force).resolve()}")
    if args.plot:
        from ._fit import plot_fit

        print(f"wrote {plot_fit(result, first_target, args.plot, force=args.force).resolve()}")
    if args.report:
        report = {
            "values": {k: v.tolist() for k, v in result.values.items()},
            "stderr": {k: v.tolist() for k, v in result.stderr.items()},
            "start": {k: v.tolist() for k, v in result.start.items()},
            **{k: getattr(result, k) for k in ("converged", "message", "num_steps", "cost", "start_cost", "residuals",
                                               "starts", "compile_time", "run_time", "psnr", "ssim", "saturated",
                                               "entangled", "eight_bit", "history")},
        }
        text = json.dumps(report, indent=2, default=lambda x: None if x != x or abs(x) == float("inf") else x) + "\n"
        print(f"wrote {atomic_write_text(args.report, text, force=args.force).resolve()}")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="phongfit",
        description="OpenGL's fixed-function lighting, exact and differentiable: render scenes "
        "and fit lights and materials to images.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    images = "OUT ends in .png (8-bit), .exr, .tif or .hdr (float)"

    render = commands.add_parser("render", help="render a scene file to an image",
                                 description="Render a scene file (.toml or .json) to an image. " + images + ".")
    render.add_argument("scene", metavar="SCENE", help="scene file, .toml or .json")
    render.add_argument("-o", "--output", required=True, metavar="OUT", help="image to write")
    render.add_argument("--force", action="store_true", help="replace OUT if it exists")
    render.set_defaults(run=_command_render)

    demo = commands.add_parser("demo", help="render the built-in ShadedCylinder and fit its light",
                               description="Render the lecture's ShadedCylinder to an image and say where, then fit its "
                               "light position and shininess to a render made from hidden true values. " + images + ".")
    demo.add_argument("-o", "--output", default="shaded_cylinder.png", metavar="OUT",
                      help="image to write (default: shaded_cylinder.png)")
    demo.add_argument("--force", action="store_true", help="replace OUT if it exists")
    demo.set_defaults(run=_command_demo)

    from ._fit import LOSSES, SOLVERS

    fit = commands.add_parser(
        "fit", help="fit lights and materials to target images",
        description="Fit the --free values of SCENE to --target (one per scene; more views with --scene and "
        "--target), or run a fitting problem file (fitting/*.toml) with its synthesised targets.")
    fit.add_argument("scene", metavar="SCENE", help="scene file (.toml/.json), or a fitting problem (.toml)")
    fit.add_argument("--target", action="append", default=[], metavar="IMG", help="target image, one per scene")
    fit.add_argument("--scene", dest="extra_scene", action="append", default=[], metavar="SCENE2",
                     help="another view's scene, sharing the free values")
    fit.add_argument("--free", nargs="+", default=[], metavar="PATH",
                     help="values to fit, e.g. lights.0.position objects.0.material.shininess")
    fit.add_argument("--solver", choices=list(SOLVERS), help="default: lm (Levenberg-Marquardt)")
    fit.add_argument("--starts", type=int, help="multi-start count (default: 8 with a light position free, else 1)")
    fit.add_argument("--loss", choices=list(LOSSES), help="robust loss for targets with outliers (default: linear)")
    fit.add_argument("--max-steps", type=int, help="solver step limit (default: 100)")
    fit.add_argument("-o", "--output", metavar="FITTED", help="write the fitted scene (.toml or .json)")
    fit.add_argument("--report", metavar="REPORT.json", help="write the result as JSON")
    fit.add_argument("--plot", metavar="FIT.png", help="write target, fit, residual and cost per step")
    fit.add_argument("--force", action="store_true", help="replace outputs that exist")
    fit.set_defaults(run=_command_fit)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        args.run(args)
    except (SceneError, FileExistsError, OSError) as error:
        print(f"phongfit {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"phongfit {args.command}: interrupted; nothing was written", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
