"""The lab's web server: a thin FastAPI layer over phongfit's public API. The page's state lives in
a `Session` per page load; frames, edits, turns and a fit's progress travel over a websocket
(`/ws`), the scene's TOML and a target's upload over HTTP."""

import asyncio
import base64
import collections
import importlib.resources
import pathlib
import secrets
import tempfile
import threading
from http.cookies import SimpleCookie
from urllib.parse import parse_qs, urlsplit

import numpy as np
from fastapi import FastAPI, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles

import phongfit

from ..._errors import PhongfitError
from ..._fit import live_steps, load_target
from ..._io import FORMATS
from ..._scene import Scene, scene_to_dict, to_toml
from ..quiz import format_answers, quiz
from . import code, controls
from .hidden import hidden_change
from .session import Session, png

MAX_UPLOAD_BYTES = 16 * 2**20
KEPT_SESSIONS = 16
COOKIE = "phongfit_lab_token"
STATIC = importlib.resources.files(__package__) / "static"


def make_app(scene: Scene, token: str | None = None, *, host: str = "127.0.0.1") -> FastAPI:
    """The lab's ASGI app for `scene`, served at `host`. It answers only requests whose Host
    header names this machine as the lab listens on it (127.0.0.1, localhost, [::1], or `host`;
    any name when `host` is a wildcard address), and refuses a websocket or a state-changing
    request whose Origin is another site's: a page elsewhere cannot drive the lab through the
    user's browser (DNS rebinding, cross-site requests). With a `token`, every request must
    carry it too, as the query's `token` or the cookie the page gets with it. The refused get
    403 (a websocket: closed with 1008)."""
    app = FastAPI(title="phongfit lab", docs_url=None, redoc_url=None, openapi_url=None)
    sessions = _Sessions(scene)

    @app.get("/", response_class=HTMLResponse)
    def page(request: Request):
        response = HTMLResponse((STATIC / "index.html").read_text(encoding="utf-8"))
        if token:
            response.set_cookie(COOKIE, token, httponly=True, samesite="strict")
        return response

    @app.post("/api/session")
    def new_session():
        return {"session": sessions.new(), "controls": controls.describe(scene), "title": scene.source}

    @app.get("/api/session/{sid}/frame.png")
    def frame(sid: str):
        session = sessions[sid]
        with session.lock:
            return Response(session.png(), media_type="image/png")

    @app.get("/api/session/{sid}/scene.toml")
    def scene_toml(sid: str):
        return Response(
            to_toml(scene_to_dict(sessions[sid].shown)),
            media_type="application/toml",
            headers={"Content-Disposition": 'attachment; filename="lab_scene.toml"'},
        )

    @app.post("/api/session/{sid}/target")
    async def upload(sid: str, request: Request, name: str = "target.png"):
        return await _upload(sessions[sid], request, name)

    @app.websocket("/ws")
    async def socket(websocket: WebSocket, session: str):
        await _converse(websocket, sessions.get(session))

    app.mount("/static", StaticFiles(directory=str(STATIC)), name="static")
    return _local(_guarded(app, token) if token else app, host)


class _Sessions:
    """The pages' sessions by their ids, the `KEPT_SESSIONS` most recently used."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self.kept: collections.OrderedDict[str, Session] = collections.OrderedDict()

    def new(self) -> str:
        sid = secrets.token_urlsafe(16)
        self.kept[sid] = Session(self.scene)
        while len(self.kept) > KEPT_SESSIONS:
            self.kept.popitem(last=False)
        return sid

    def get(self, sid: str) -> Session | None:
        if sid in self.kept:
            self.kept.move_to_end(sid)
        return self.kept.get(sid)

    def __getitem__(self, sid: str) -> Session:
        session = self.get(sid)
        if session is None:
            raise HTTPException(404, "no such session; reload the page")
        return session


async def _upload(session: Session, request: Request, name: str) -> Response:
    """A target image the page uploads, read as a fit reads it; a refused one's error (400, 413)."""
    suffix = pathlib.Path(name).suffix.lower()
    if suffix not in FORMATS:
        return _error(f"{name}: a target image ends in {', '.join(FORMATS)}")
    body = bytearray()
    async for chunk in request.stream():
        body += chunk
        if len(body) > MAX_UPLOAD_BYTES:
            return _error(f"{name}: over {MAX_UPLOAD_BYTES // 2**20} MiB; a target is at most that", 413)
    with tempfile.TemporaryDirectory() as folder:
        path = pathlib.Path(folder) / f"target{suffix}"
        path.write_bytes(body)
        try:
            image, _ = load_target(path, session.shown)
        except PhongfitError as error:
            return _error(str(error).replace(str(path), name))
    session.target, session.hidden = image, None
    return Response(png(image), media_type="image/png")


async def _converse(websocket: WebSocket, state: Session | None) -> None:
    """A page's websocket: its first frame, then an answer to each of its messages, and whatever
    a fit it started posts from its thread, in order."""
    await websocket.accept()
    if state is None:
        await websocket.send_json({"type": "error", "message": "no such session; reload the page"})
        await websocket.close()
        return
    loop = asyncio.get_running_loop()
    outbox: asyncio.Queue = asyncio.Queue()

    def post(message) -> None:  # from any thread
        loop.call_soon_threadsafe(outbox.put_nowait, message)

    async def sender():
        while True:
            message = await outbox.get()
            if isinstance(message, bytes):
                await websocket.send_bytes(message)
            else:
                await websocket.send_json(message)

    sending = asyncio.create_task(sender())
    try:
        await outbox.put(await asyncio.to_thread(_answer, state, {"op": "frame"}, post))
        while True:
            message = await websocket.receive_json()
            await outbox.put(await asyncio.to_thread(_answer, state, message, post))
    except WebSocketDisconnect:
        pass
    finally:
        sending.cancel()


def _error(message: str, status: int = 400) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


def _image_message(kind: str, image: np.ndarray, **fields) -> dict:
    return {"type": kind, "png": base64.b64encode(png(image)).decode("ascii"), **fields}


def _answer(session: Session, message: dict, post):
    """What the page's `message` asks of `session`: a frame (bytes) after an edit, a turn or a
    light's drag (the lights' markers posted just before it, once the page watches them); or a
    JSON message; a refused value's one-line error as {"type": "error"}."""
    op = message.get("op") if isinstance(message, dict) else None
    with session.lock:
        try:
            if op in FRAMES:
                FRAMES[op](session, message)
                if op in REBUILT:
                    post({"type": "controls", "controls": controls.describe(session.scene)})
                if session.watching:
                    post({"type": "markers", "markers": session.markers()})
                return session.png()
            if op in ANSWERS:
                return ANSWERS[op](session, message, post)
        except PhongfitError as error:
            return {"type": "error", "message": str(error)}
        except KeyError as error:
            return {"type": "error", "message": f"{error.args[0]}: not a value of this scene"}
    return {"type": "error", "message": f"unknown request {op!r}"}


FRAMES = {  # the requests answered by a new frame
    "set": lambda s, m: s.set(str(m.get("path")), m.get("value")),
    "turn": lambda s, m: s.turn(float(m.get("dx", 0)), float(m.get("dy", 0))),
    "reset_view": lambda s, m: s.reset_view(),
    "drag_light": lambda s, m: s.drag_light(int(m.get("light")), float(m.get("x")), float(m.get("y"))),
    "frame": lambda s, m: None,
    "add_light": lambda s, m: s.add_light(),
    "remove_light": lambda s, m: s.remove_light(int(m.get("light"))),
    "add_object": lambda s, m: s.add_object(),
    "remove_object": lambda s, m: s.remove_object(str(m.get("object"))),
}
REBUILT = ("add_light", "remove_light", "add_object", "remove_object")  # the page's controls made anew
ANSWERS = {  # the requests answered by a JSON message
    "code": lambda s, m, post: {"type": "code", "text": code.gl_program(s.scene, s.rotation)},
    "sensitivity": lambda s, m, post: _sensitivity(s, str(m.get("free"))),
    "hidden": lambda s, m, post: _hidden(s),
    "fit": lambda s, m, post: _start_fit(s, m.get("free"), post),
    "explain": lambda s, m, post: _explain(s),
    "quiz": lambda s, m, post: {"type": "quiz", "answers": [_quiz_answer(a) for a in quiz(s.shown)]},
    "watch_lights": lambda s, m, post: _watch(s),
}


def _watch(session: Session) -> dict:
    """From now on, each frame comes after the lights' markers; these are the current ones."""
    session.watching = True
    return {"type": "lights", "markers": session.markers()}


def _quiz_answer(answer) -> dict:
    """One question's answer as `phongfit quiz` prints it, with the renders it compares."""
    images = [
        {"caption": caption, "png": base64.b64encode(png(image)).decode("ascii")} for caption, image in answer.images
    ]
    return {"text": format_answers([answer]), "images": images}


def _sensitivity(session: Session, free: str) -> dict:
    """∂(R+G+B)/∂value × its typical scale, as a diverging map (white: no change) over a grey
    copy of the render."""
    import matplotlib

    result = phongfit.sensitivity(session.shown, [free])
    shown = (result.scales[:, None, None] * result.derivatives.sum(-1)).sum(0)
    limit = max(float(np.abs(shown).max()), 1e-12)
    heat = matplotlib.colormaps["RdBu_r"](0.5 + 0.5 * shown / limit)
    grey = result.image[..., :3].mean(-1, keepdims=True)
    covered = np.abs(shown) > 1e-3 * limit
    image = np.where(covered[..., None], heat[..., :3], 0.25 + 0.5 * grey)
    return _image_message("sensitivity", image, free=free, limit=limit, labels=list(result.labels))


def _hidden(session: Session) -> dict:
    """A random change of one group of the shown scene's values (`hidden.hidden_change`), kept
    from the page: only its image is sent, until the page's fit has recovered it."""
    try:
        group, values, image = hidden_change(session.shown, np.random.default_rng())
    except ValueError as error:
        return {"type": "error", "message": str(error)}
    session.target = image[..., :3]
    session.hidden = {"group": group, "values": {p: np.asarray(v).tolist() for p, v in values.items()}}
    return _image_message("target", image, hidden=True)


class FitRun:
    """A fit running in its own thread; its steps are posted to the page as the solver takes them
    (`live_steps`), then the result (with the hidden change, if the target was one)."""

    def __init__(self, scene: Scene, target: np.ndarray, free: list[str], hidden: dict | None, post):
        self.post = post
        self.thread = threading.Thread(target=self.run, args=(scene, target, free, hidden), daemon=True)
        self.thread.start()

    def run(self, scene, target, free, hidden):
        try:
            with live_steps():
                result = phongfit.fit(scene, target, free, verbose=self.step)
        except PhongfitError as error:
            self.post({"type": "fit_error", "message": str(error)})
            return
        self.post({**_fit_message(result, target), "hidden": hidden})

    def step(self, step: int, cost: float) -> None:
        self.post({"type": "fit_step", "step": step, "cost": cost})


def _start_fit(session: Session, free, post) -> dict:
    if session.target is None:
        return {"type": "error", "message": "no target: upload an image or press hidden change first"}
    if session.fit is not None and session.fit.thread.is_alive():
        return {"type": "error", "message": "a fit is running; wait for it to finish"}
    if not isinstance(free, list) or not free or not all(isinstance(p, str) for p in free):
        return {"type": "error", "message": "tick at least one value to fit"}
    session.fit = FitRun(session.shown, session.target, free, session.hidden, post)
    return {"type": "fit_started", "free": free}


def _fit_message(result, target: np.ndarray) -> dict:
    """Fitted ± σ per value ("at the bound" with its one-sided limit, "not determined" where the
    images do not determine it), PSNR, and the residual |target − fit| (×4) as an image."""
    rows = []
    for path, value in result.values.items():
        stderr = np.asarray(result.stderr[path], np.float64)
        limit = result.limits.get(path)
        rows.append(
            {
                "path": path,
                "value": np.asarray(value).tolist(),
                "stderr": np.where(np.isfinite(stderr), stderr, -1).tolist(),
                "at_bound": limit is not None and bool(np.isfinite(limit).any()),
                "limit": None if limit is None else np.where(np.isfinite(limit), limit, np.nan).tolist(),
                "determined": not any(path in e for e in result.entangled),
            }
        )
    fitted = phongfit.render(result.scene)[..., :3]
    residual = np.clip(4 * np.abs(fitted - target), 0, 1)
    return _image_message(
        "fit_done",
        residual,
        rows=rows,
        psnr=result.psnr,
        converged=result.converged,
        message=result.message,
        entangled=result.entangled,
        report=result.report(),
    )


def _explain(session: Session) -> dict:
    if session.target is None:
        return {"type": "error", "message": "no target: upload an image or press hidden change first"}
    explanations = phongfit.explain(session.shown, session.target)
    best = explanations[0]
    answer = {
        "type": "explain",
        "good": best.good,
        "text": phongfit.format_explanations(explanations),
        "best": {"group": best.group, "gl": list(best.gl), "free": list(best.values)},
        "runners_up": [{"group": e.group, "gl": list(e.gl), "evidence": e.evidence} for e in explanations[1:4]],
    }
    return answer


LOCAL_NAMES = ("127.0.0.1", "localhost", "::1")
WILDCARDS = ("0.0.0.0", "::", "")
SAFE_METHODS = ("GET", "HEAD", "OPTIONS")


def _local(app, host: str):
    """`app` answering only requests to this machine's names and from its own pages (see
    `make_app`)."""
    names = None if host in WILDCARDS else {*LOCAL_NAMES, host.strip("[]").lower()}

    async def local(scope, receive, send):
        if scope["type"] in ("http", "websocket"):
            headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope.get("headers", ())}
            where = headers.get("host", "")
            checks_origin = scope["type"] == "websocket" or scope.get("method") not in SAFE_METHODS
            if names is not None and _hostname(where) not in names:
                return await _refuse(scope, receive, send, f"this lab answers requests to {', '.join(sorted(names))}")
            if checks_origin and "origin" in headers and urlsplit(headers["origin"]).netloc.lower() != where.lower():
                return await _refuse(scope, receive, send, "this lab answers only its own pages")
        await app(scope, receive, send)

    return local


def _hostname(host_header: str) -> str:
    """The name in a Host header, without its port: "[::1]:8000" -> "::1"."""
    return (urlsplit(f"//{host_header}").hostname or "").lower()


async def _refuse(scope, receive, send, message: str) -> None:
    if scope["type"] == "websocket":
        await send({"type": "websocket.close", "code": 1008})
        return
    await JSONResponse({"error": message}, status_code=403)(scope, receive, send)


def _guarded(app, token: str):
    """`app` refusing (403) every HTTP request and websocket without `token` in its query or
    cookie."""

    async def guarded(scope, receive, send):
        if scope["type"] in ("http", "websocket") and not _carries(scope, token):
            return await _refuse(scope, receive, send, "this lab needs the token its URL carries")
        await app(scope, receive, send)

    return guarded


def _carries(scope, token: str) -> bool:
    given = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token", [""])[0]
    cookies = SimpleCookie()
    for name, value in scope.get("headers", ()):
        if name == b"cookie":
            cookies.load(value.decode("latin-1"))
    kept = cookies[COOKIE].value if COOKIE in cookies else ""
    return any(secrets.compare_digest(x.encode(), token.encode()) for x in (given, kept) if x)
