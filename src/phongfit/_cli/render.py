"""`phongfit render`: a scene file to an image."""

import argparse
import pathlib
import time

from ._flags import IMAGES, SCENE, force


def add(parser: argparse.ArgumentParser) -> None:
    parser.description = "Render a scene file (.toml or .json) to an image. " + IMAGES + "."
    parser.add_argument("scene", metavar="SCENE", help=SCENE)
    parser.add_argument("-o", "--output", required=True, metavar="OUT", help="image to write")
    force(parser)
    parser.set_defaults(inputs={"scene": "scene"}, outputs={"output": "image"})


def run(args: argparse.Namespace) -> int:
    from .._scene import load_scene

    render_to(load_scene(args.scene), args.scene, pathlib.Path(args.output), args.force)
    return 0


def render_to(scene, source: str, output: pathlib.Path, force: bool) -> None:
    """Render `scene` (read from `source`; "" for the built-in one) to `output`, saying what it
    renders and where it wrote it."""
    from .._io import write_image
    from .._render import render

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
