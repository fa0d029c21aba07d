"""The flags more than one command takes, each declared here once, and what they give."""

import argparse

from .._errors import ArgumentError

# Python arguments whose flag is not --argument-name
FLAGS = {"groups": "--group", "scenes": "--scene", "targets": "--target"}

SCENE = "scene file, .toml or .json"
IMAGES = "OUT ends in .png (8-bit), .exr, .tif or .hdr (float)"


def at_least_one(text: str) -> int:
    """argparse's type for a count: a whole number of at least 1."""
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1; got {text!r}")
    return int(text)


def free(parser: argparse.ArgumentParser, what: str) -> None:
    """--free PATH...: the values the command works on; `what` says what it does with them."""
    parser.add_argument("--free", nargs="+", default=[], metavar="PATH", help=what)


def force(parser: argparse.ArgumentParser) -> None:
    """--force: replace outputs that exist (refused otherwise, by the checks)."""
    parser.add_argument("--force", action="store_true", help="replace outputs that exist")


def print_json(parser: argparse.ArgumentParser, what: str) -> None:
    """--json: print `what` as JSON instead of as text."""
    parser.add_argument("--json", action="store_true", help=f"print {what} as JSON")


def write_json(parser: argparse.ArgumentParser, what: str, metavar: str) -> None:
    """--json FILE: also write `what` as JSON to FILE (an output, of kind "json")."""
    parser.add_argument("--json", metavar=metavar, help=f"also write {what} as JSON")


def solve(parser: argparse.ArgumentParser) -> None:
    """The free values and the solve's options, as `fit` and `fit-batch` take them."""
    free(parser, "values to fit, e.g. lights.0.position objects.0.material.shininess")
    # the names, not the choices of phongfit._fit's tables: that import is the heavy one (the API refuses others)
    parser.add_argument(
        "--solver", metavar="NAME", help="lm (Levenberg-Marquardt, the default), dogleg, gauss-newton or bfgs"
    )
    parser.add_argument(
        "--starts",
        type=at_least_one,
        help="multi-start count (default: 8 with a positional light's position free, else 1)",
    )
    parser.add_argument(
        "--loss", metavar="NAME", help="robust loss for targets with outliers: huber or cauchy (default: linear)"
    )
    parser.add_argument("--max-steps", type=at_least_one, help="solver step limit (default: 100)")
    parser.add_argument(
        "--target-encoding",
        metavar="ENCODING",
        help="linear: compare the targets as they are (GL's and phongfit's files); srgb: decode them through the "
        "sRGB curve first (a camera's or a physically based renderer's PNG). Default: linear",
    )
    parser.add_argument(
        "--lossy",
        action="store_true",
        default=None,
        help="the targets are JPEGs (a camera's, the web's): read them, and include their compression error in the "
        "standard errors (a JPEG is refused without it)",
    )


def solve_options(args: argparse.Namespace) -> dict:
    """The fit options given by the flags of `solve`."""
    options = dict(
        solver=args.solver,
        starts=args.starts,
        loss=args.loss,
        max_steps=args.max_steps,
        encoding=args.target_encoding,
        lossy=args.lossy,
    )
    return {k: v for k, v in options.items() if v is not None}


def needs_free(args: argparse.Namespace) -> list[str]:
    """The --free values of a command that fits them, refused before any work when there are none."""
    if not args.free:
        raise ArgumentError("free", "", "name at least one parameter to fit, e.g. --free lights.0.position")
    return args.free
