"""`phongfit bench`: phongfit's speed, measured beside NumPy and Mesa's llvmpipe in one run."""

import argparse

from ._flags import force, write_json


def add(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Measure, side by side in one run, forward lighting throughput against a NumPy implementation of the same "
        "equation and against Mesa's llvmpipe (through OSMesa, when PyOpenGL and libOSMesa are present), "
        "derivative costs, image formation, compile times, fits against scipy, memory and batched fitting, and "
        "print the ratios and whether each meets its target (docs/performance.md)."
    )
    write_json(parser, "the measurements", "OUT.json")
    parser.add_argument("--quick", action="store_true", help="a small subset of the measurements")
    force(parser)
    parser.set_defaults(inputs={}, outputs={"json": "json"})


def run(args: argparse.Namespace) -> int:
    from ..tools.bench import main as bench

    bench(args.quick, args.json, args.force)
    return 0
