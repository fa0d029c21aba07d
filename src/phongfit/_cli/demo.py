"""`phongfit demo`: the lecture's ShadedCylinder rendered, and its light fitted back."""

import argparse
import pathlib

from ._flags import IMAGES, force
from .render import render_to

TRUTH = {"lights.0.position": [40.0, 80.0, 50.0], "objects.cylinder.material.shininess": 25.0}


def add(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Render the lecture's ShadedCylinder to an image and say where, then fit its light position and "
        "shininess to a render made from hidden true values. " + IMAGES + "."
    )
    parser.add_argument(
        "-o", "--output", default="shaded_cylinder.png", metavar="OUT", help="image to write (default: %(default)s)"
    )
    force(parser)
    parser.set_defaults(inputs={}, outputs={"output": "image"})


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import fit
    from .._params import parametrize
    from .._scene import default_scene

    scene = default_scene()
    render_to(scene, "", pathlib.Path(args.output), args.force)
    print(
        "\nfitting the light position and shininess to a render from hidden true values, "
        "starting from the scene's own values:",
        flush=True,
    )
    _, render_fn = parametrize(scene, list(TRUTH))
    target = render_fn({k: np.asarray(v, np.float32) for k, v in TRUTH.items()})
    result = fit(scene, np.asarray(target), list(TRUTH), starts=1)
    print(result.report())
    print(f"\n{'parameter':<44} {'true':>24} {'recovered ± stderr':>48}")
    for path, truth in TRUTH.items():
        print(f"{path:<44} {str(truth):>24} {result.estimate(path):>48}")
    return 0
