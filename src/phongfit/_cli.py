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


def _command_demo(args) -> None:
    from ._scene import default_scene

    _render_to(default_scene(), "", pathlib.Path(args.output), args.force)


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

    demo = commands.add_parser("demo", help="render the built-in ShadedCylinder scene",
                               description="Render the lecture's ShadedCylinder to an image and say where. " + images + ".")
    demo.add_argument("-o", "--output", default="shaded_cylinder.png", metavar="OUT",
                      help="image to write (default: shaded_cylinder.png)")
    demo.add_argument("--force", action="store_true", help="replace OUT if it exists")
    demo.set_defaults(run=_command_demo)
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
