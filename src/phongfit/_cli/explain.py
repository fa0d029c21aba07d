"""`phongfit explain`: which one group of lighting values turns a scene's render into a target."""

import argparse

from ._flags import SCENE, print_json
from ._warnings import warning_lines


def add(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Fit each candidate group of values alone (a light's position, colours, attenuation, spot, frame; a "
        "material's colours, shininess; the light-model ambient), rank them by BIC, and print the best as GL calls "
        "with the runners-up, or say that no group explains the difference."
    )
    parser.add_argument("scene", metavar="SCENE", help=SCENE)
    parser.add_argument("target", metavar="TARGET", help="target image (.png 8-bit, .exr/.tif/.hdr float)")
    parser.add_argument(
        "--group",
        action="append",
        metavar="NAME",
        help='restrict to a candidate group, e.g. "lights.0 position" (repeatable)',
    )
    parser.add_argument(
        "--target-encoding",
        metavar="ENCODING",
        default="linear",
        help="how TARGET holds its colours, linear or srgb, as for phongfit fit (default: linear)",
    )
    print_json(parser, "the explanations")
    parser.set_defaults(inputs={"scene": "scene", "target": "image"}, outputs={})


def run(args: argparse.Namespace) -> int:
    import json

    from .._explain import explain, format_explanations

    with warning_lines("explain"):
        explanations = explain(args.scene, args.target, groups=args.group or None, encoding=args.target_encoding)
    if args.json:
        print(json.dumps([e.to_dict() for e in explanations], indent=2))
    else:
        print(f"what changed between {args.scene} and {args.target}:")
        print(format_explanations(explanations))
    return 0
