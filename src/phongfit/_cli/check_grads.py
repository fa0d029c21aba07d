"""`phongfit check-grads`: the image's derivatives by autodiff against finite differences."""

import argparse

from ._flags import SCENE, free


def add(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "For each component of the --free values of SCENE, compare the derivative of a fixed random projection of "
        "the image by forward-mode autodiff with central finite differences, in float64, as Ceres' "
        "GradientChecker does. Exit status 1 if any relative error is over --tolerance (a value on a kink of GL's "
        "equation, where a vertex sits on n.L = 0 or on the spot cone's edge, has no derivative there and is "
        "flagged too), 2 on bad input."
    )
    parser.add_argument("scene", metavar="SCENE", help=SCENE)
    free(parser, "values to check, e.g. lights.0.position objects.0.material.shininess")
    parser.add_argument(
        "--tolerance", type=float, default=1e-6, metavar="T", help="largest relative error accepted (default: 1e-6)"
    )
    parser.add_argument(
        "--step",
        type=float,
        metavar="H",
        help="finite-difference step relative to each value's scale (default: eps^(1/3) = 6.1e-6)",
    )
    parser.set_defaults(inputs={"scene": "scene"}, outputs={})


def run(args: argparse.Namespace) -> int:
    from .._gradcheck import check_gradients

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
