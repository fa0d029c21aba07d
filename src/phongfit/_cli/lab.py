"""`phongfit lab`: the lighting lab, a local web page with every GL value of a scene at hand."""

import argparse

from .._errors import ArgumentError
from ._flags import SCENE

LOCAL = ("127.0.0.1", "localhost", "::1")  # hosts served without a token


def add(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Serve a local web page with SCENE (default: the built-in ShadedCylinder) rendered by phongfit: a control "
        "for every GL value, a trackball, the GL code, sensitivity maps, fits and explain. Prints the page's URL "
        "first and opens it in the browser. With a --host other than 127.0.0.1 the URL carries a random token, and "
        "requests without it are refused."
    )
    parser.add_argument("scene", nargs="?", metavar="SCENE", help=SCENE)
    parser.add_argument(
        "--port", type=int, default=8765, help="port to listen on (default: %(default)s; 0: a free one)"
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default: %(default)s)")
    parser.add_argument("--no-browser", action="store_true", help="do not open the page in a browser")
    parser.set_defaults(inputs={"scene": "scene"}, outputs={})


def run(args: argparse.Namespace) -> int:
    import secrets
    import webbrowser

    import uvicorn

    from .._scene import default_scene, load_scene
    from ..tools.lab.server import make_app

    scene = load_scene(args.scene) if args.scene else default_scene()
    token = None if args.host in LOCAL else secrets.token_urlsafe(24)
    listener = _listen(args.host, args.port)
    port = listener.getsockname()[1]
    host = f"[{args.host}]" if ":" in args.host else args.host
    url = f"http://{host}:{port}/" + (f"?token={token}" if token else "")
    print(url, flush=True)
    print(f"serving {args.scene or 'the built-in ShadedCylinder'}; Ctrl-C stops", flush=True)
    if not args.no_browser:
        webbrowser.open(url)
    server = uvicorn.Server(uvicorn.Config(make_app(scene, token, host=args.host), log_level="warning"))
    server.run(sockets=[listener])
    print("phongfit lab: stopped")
    return 0


def _listen(host: str, port: int):
    """A socket listening on `host`:`port`, so that a browser opened at once waits in the backlog
    until uvicorn serves; an ArgumentError naming --port if it cannot."""
    import socket

    listener = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET)
    try:
        listener.bind((host, port))
        listener.listen()
    except OSError as error:
        raise ArgumentError(
            "port", "", f"cannot listen on {host}:{port} ({error.strerror}); choose another --port, or 0 for a free one"
        ) from None
    return listener
