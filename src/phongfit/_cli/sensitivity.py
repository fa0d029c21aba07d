"""`phongfit sensitivity`: what each lighting value does to the image, as a grid of derivative
images and each value's effect in and outside the highlight."""

import argparse

from ._flags import SCENE, force, free, write_json


def add(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "For each component of the --free values of SCENE (default: every light's position, colours, attenuation "
        "and spot, every material's colours and shininess, and the light-model ambient), the image "
        "d(image)/d(value) by forward-mode autodiff, as a labelled grid of R+G+B derivatives times each value's "
        "typical scale in a diverging colour map (-o, .png), and each value's effect inside the specular highlight "
        "and elsewhere on the objects (--json)."
    )
    parser.add_argument("scene", metavar="SCENE", help=SCENE)
    free(parser, "values to differentiate by (default: all of them), e.g. objects.0.material.shininess")
    parser.add_argument("-o", "--output", required=True, metavar="GRID.png", help="the grid of derivative images")
    write_json(parser, "each value's effects", "EFFECTS.json")
    force(parser)
    parser.set_defaults(inputs={"scene": "scene"}, outputs={"output": "plot", "json": "json"})


def run(args: argparse.Namespace) -> int:
    from .._scene import load_scene
    from .._sensitivity import sensitivity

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
    return 0
