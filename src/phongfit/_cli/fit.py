"""`phongfit fit`: the --free values of scene files fitted to target images, or a fitting problem
file run with its synthesised targets; the fitted scene, report, plot and render written only
when the fit is to be trusted, its solver converged and no outliers pull it (or
--write-unconverged)."""

import argparse
import json
import sys

from .._errors import ArgumentError
from ._checks import check_files, check_targets
from ._flags import force, needs_free, solve, solve_options
from ._warnings import warning_lines


def add(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Fit the --free values of SCENE to --target (one per scene; more views with --scene and --target), or "
        "run a fitting problem file (fitting/*.toml) with its synthesised targets."
    )
    parser.add_argument("scene", metavar="SCENE", help="scene file (.toml/.json), or a fitting problem (.toml)")
    parser.add_argument("--target", action="append", default=[], metavar="IMG", help="target image, one per scene")
    parser.add_argument(
        "--scene",
        dest="extra_scene",
        action="append",
        default=[],
        metavar="SCENE2",
        help="another view's scene, sharing the free values",
    )
    solve(parser)
    parser.add_argument(
        "--mask",
        action="append",
        default=[],
        metavar="MASK",
        help="pixels to fit in a --target: an image, non-zero where fitted, of its size, or 'alpha' (its alpha "
        "channel); one per --target, in order (default: the pixels an object covers)",
    )
    parser.add_argument("-o", "--output", metavar="FITTED", help="write the fitted scene (.toml or .json)")
    parser.add_argument("--report", metavar="REPORT.json", help="write the result as JSON")
    parser.add_argument("--plot", metavar="FIT.png", help="write target, fit, residual and cost per step")
    parser.add_argument(
        "--render", metavar="FITTED.png", help="write the fitted scene's render (.png, .exr, .tif or .hdr)"
    )
    force(parser)
    parser.add_argument(
        "--write-unconverged",
        action="store_true",
        help="write the outputs even when the solver did not converge, or outliers pull the fit (exit status 1 all "
        "the same)",
    )
    parser.set_defaults(
        inputs={"scene": "scene", "extra_scene": "scene", "target": "image"},
        outputs={"output": "scene", "report": "json", "plot": "plot", "render": "image"},
    )


def run(args: argparse.Namespace) -> int:
    from .._problems import is_problem_file, load_problem

    problem = load_problem(args.scene) if is_problem_file(args.scene) else None
    more = [(mask, "image") for mask in args.mask if mask != "alpha"]
    if problem is not None:
        more = _problem_files(args, problem)
    if more:  # main() checked the options' own files; again with these, that no output is one of them
        check_files(args, more)
    check_targets(args.target, args.mask, bool(args.lossy))
    options = dict(solve_options(args), verbose=sys.stdout.isatty(), history=bool(args.plot))
    if problem is None:
        result, first_target = _fit_files(args, options), args.target[0]
        failures = []
    else:
        print(f"fitting problem {problem.name}: {problem.description}", flush=True)
        result = problem.solve(**options)
        first_target = problem.targets()[0] if args.plot else None
        print(result.report())
        failures = problem.check(result)
        print("expected outcome: " + ("met" if not failures else "NOT met: " + "; ".join(failures)))
    if not result.trusted and not args.write_unconverged:
        _say_unconverged(args, result)
        return 1
    _write(args, result, first_target)
    return 1 if not result.trusted or failures else 0


def _problem_files(args: argparse.Namespace, problem) -> list[tuple[str, str]]:
    """A fitting problem's inputs, its views' scene files and targets, refusing the options that
    the problem's file gives itself."""
    if args.mask or args.target_encoding or args.lossy:
        flag = "mask" if args.mask else "target_encoding" if args.target_encoding else "lossy"
        raise ArgumentError(flag, "", "a fitting problem's targets and how they are read come from its file")
    files = [(scene.source, "scene") for scene, _ in problem.views] + [(t, "image") for _, t in problem.views]
    return [(str(path), kind) for path, kind in files if path]


def _fit_files(args: argparse.Namespace, options: dict):
    """The fit of the scene files to the --target images (by the API's `phongfit.fit`); its
    report printed."""
    from .. import fit
    from .._params import parse
    from .._scene import load_scene

    free = needs_free(args)
    scenes = [args.scene, *args.extra_scene]
    if len(args.target) != len(scenes):
        raise ArgumentError(
            "target", "", f"{len(args.target)} targets for {len(scenes)} scenes; give one --target per scene"
        )
    loaded = [load_scene(s) for s in scenes]
    for path in free:  # a free path the scene does not have is refused before the fit is announced
        parse(loaded[0], path)
    print(f"fitting {', '.join(free)} to {', '.join(args.target)}", flush=True)
    with warning_lines("fit"):
        result = fit(loaded, list(args.target), free, mask=args.mask or None, **options)
    print(result.report())
    return result


def _say_unconverged(args: argparse.Namespace, result) -> None:
    outputs = [o for o in (args.output, args.plot, args.render, args.report) if o]
    if outputs:
        why = f"not converged ({result.message})" if not result.converged else "not to be trusted: outliers pull it"
        print(
            f"{why}: wrote nothing; pass --write-unconverged to write the best values found to {', '.join(outputs)}",
            file=sys.stderr,
        )


def _write(args: argparse.Namespace, result, first_target) -> None:
    """The outputs asked for: the fitted scene, the plot, the fitted render, the report."""
    from .._io import atomic_write_text, write_image
    from .._render import render
    from .._scene import save_scene

    if args.output:
        print(f"wrote {save_scene(result.scene, args.output, force=args.force).resolve()}")
    if args.plot:
        print(f"wrote {result.plot(args.plot, first_target, force=args.force).resolve()}")
    if args.render:
        print(f"wrote {write_image(args.render, render(result.scene), force=args.force).resolve()}")
    if args.report:
        text = json.dumps(result.to_dict(), indent=2) + "\n"
        print(f"wrote {atomic_write_text(args.report, text, force=args.force).resolve()}")
