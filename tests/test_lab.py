"""The lab's server (phongfit lab) through Starlette's test client: frames are phongfit's
renders, edits and turns change them, refused values answer with the CLI's one-line error, the
token is enforced, sessions are apart, uploads are checked."""

import base64
import pathlib
import signal
import socket
import subprocess
import sys
import tempfile
import urllib.error
import urllib.request

import numpy as np
import pytest
from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

import phongfit
from phongfit import internals
from phongfit.tools.lab import controls as lab_controls, session as lab_session
from phongfit.tools.lab.server import MAX_UPLOAD_BYTES, make_app

SHININESS = "objects.0.material.shininess"
LAB = "http://127.0.0.1:8000"  # where the command serves it: the lab answers only requests to this machine
WS = "ws://127.0.0.1:8000"  # the test client sends its websockets to "testserver" unless given the whole URL


def decode(png: bytes) -> np.ndarray:
    """A PNG's bytes as uint8 (H, W, 4)."""
    with tempfile.NamedTemporaryFile(suffix=".png") as f:
        f.write(png)
        f.flush()
        return np.round(phongfit.read_image(f.name) * 255).astype(np.uint8)


def eight_bit(scene) -> np.ndarray:
    return np.round(255 * np.clip(phongfit.render(scene), 0, 1)).astype(np.uint8)


@pytest.fixture(scope="module")
def scene():
    return phongfit.default_scene()


@pytest.fixture(scope="module")
def client(scene):
    with TestClient(make_app(scene), base_url=LAB) as c:
        yield c


def open_session(client) -> str:
    answer = client.post("/api/session")
    assert answer.status_code == 200
    return answer.json()["session"]


def test_page_and_controls(client):
    page = client.get("/")
    assert page.status_code == 200 and "lab.js" in page.text
    assert client.get("/static/lab.js").status_code == 200
    info = client.post("/api/session").json()
    controls = {c["path"]: c for g in info["controls"] for c in g["controls"]}
    # every GL value the issue lists has its control, named as GL names it
    for path, gl in {
        "lights.0.position": "GL_POSITION",
        "lights.0.quadratic_attenuation": "GL_QUADRATIC_ATTENUATION",
        "lights.0.spot_cutoff": "GL_SPOT_CUTOFF",
        "lights.0.enabled": "glEnable(GL_LIGHT0)",
        "light_model.two_side": "GL_LIGHT_MODEL_TWO_SIDE",
        "objects.0.back_material.emission": "GL_BACK GL_EMISSION",
        "objects.0.material.ambient_and_diffuse": "GL_FRONT_AND_BACK GL_AMBIENT_AND_DIFFUSE",
        "objects.0.mesh.strips": "drawCylinder strips",
        "objects.0.shade_model": "glShadeModel",
    }.items():
        assert controls[path]["gl"] == gl
    assert controls[SHININESS]["value"] == 10.0 and controls[SHININESS]["max"] == 128.0
    assert controls["lights.0.spot_cutoff"]["special"] == 180.0


def test_frame_is_phongfits_render(client, scene):
    sid = open_session(client)
    assert np.array_equal(decode(client.get(f"/api/session/{sid}/frame.png").content), eight_bit(scene))
    with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
        assert np.array_equal(decode(ws.receive_bytes()), eight_bit(scene))


def test_lighting_change_equals_a_render_of_the_edited_scene(client, scene):
    sid = open_session(client)
    with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
        before = decode(ws.receive_bytes())
        ws.send_json({"op": "set", "path": SHININESS, "value": 40.0})
        after = decode(ws.receive_bytes())
        ws.send_json({"op": "set", "path": "objects.0.material.ambient_and_diffuse", "value": [0.2, 0.6, 0.3, 1.0]})
        green = decode(ws.receive_bytes())
    data = phongfit.scene_to_dict(scene)
    data["objects"][0]["material"]["shininess"] = 40.0
    assert not np.array_equal(before, after)
    assert np.array_equal(after, eight_bit(phongfit.load_scene(data)))
    data["objects"][0]["material"].update(ambient=[0.2, 0.6, 0.3, 1.0], diffuse=[0.2, 0.6, 0.3, 1.0])
    assert np.array_equal(green, eight_bit(phongfit.load_scene(data)))


def test_geometry_change_prepares_again(client, scene):
    sid = open_session(client)
    with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
        ws.receive_bytes()
        ws.send_json({"op": "set", "path": "objects.0.mesh.strips", "value": 5})
        five = decode(ws.receive_bytes())
    data = phongfit.scene_to_dict(scene)
    data["objects"][0]["mesh"]["strips"] = 5
    assert np.array_equal(five, eight_bit(phongfit.load_scene(data)))


def test_bad_value_answers_the_one_line_error_and_the_server_goes_on(client, scene):
    sid = open_session(client)
    with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
        ws.receive_bytes()
        ws.send_json({"op": "set", "path": "lights.0.spot_cutoff", "value": 100.0})
        error = ws.receive_json()
        data = phongfit.scene_to_dict(scene)
        data["lights"][0]["spot_cutoff"] = 100.0
        with pytest.raises(phongfit.SceneError) as raised:
            phongfit.load_scene(data)
        assert error == {"type": "error", "message": str(raised.value)}
        assert "\n" not in error["message"] and "spot_cutoff" in error["message"]
        ws.send_json({"op": "set", "path": "camera.width", "value": 64})  # not a control: no path from the page
        assert ws.receive_json()["message"] == "camera.width: not a value of this scene"
        ws.send_json({"op": "set", "path": SHININESS, "value": 10.0})
        assert np.array_equal(decode(ws.receive_bytes()), eight_bit(scene))


def test_trackball_turns_the_scene_world_lights_with_it(client, scene):
    sid = open_session(client)
    with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
        still = decode(ws.receive_bytes())
        ws.send_json({"op": "turn", "dx": 60, "dy": 0})
        turned = decode(ws.receive_bytes())
    assert not np.array_equal(still, turned)
    R = lab_session.rotation(np.array([0.0, 1.0, 0.0]), np.radians(60 * lab_session.TRACKBALL_DEGREES_PER_PIXEL))
    assert np.array_equal(turned, eight_bit(lab_session.turned(scene, R)))
    # modelview = view · R · model: an eye-frame light stays; a world-frame light turns, and the
    # light's placement is the world one rotated
    world = scene.with_light_frame(0, "world")
    shown = lab_session.turned(world, R)
    assert np.allclose(shown.lights[0].model_matrix, R) and np.allclose(
        lab_session.turned(scene, R).lights[0].model_matrix, np.eye(4)
    )
    assert np.allclose(shown.objects[0].model_matrix, R @ scene.objects[0].model_matrix)


def test_turns_equal_renders_of_the_downloaded_state(scene, tmp_path):
    # a per-pixel object beside the cylinder and a world-frame light: each frame after a drag is
    # phongfit.render of the state the page would download
    data = phongfit.scene_to_dict(scene.with_light_frame(0, "world"))
    ball = {"name": "ball", "mesh": {"primitive": "sphere"}, "lighting": "pixel", "material": {"shininess": 40.0}}
    data["objects"].append({**ball, "model_matrix": [[3, 0, 0, 4], [0, 3, 0, 1], [0, 0, 3, 0], [0, 0, 0, 1]]})
    with TestClient(make_app(phongfit.load_scene(data)), base_url=LAB) as client:
        sid = open_session(client)
        with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
            ws.receive_bytes()
            for dx, dy in ((60, 0), (0, -40), (25, 35)):
                ws.send_json({"op": "turn", "dx": dx, "dy": dy})
                frame = decode(ws.receive_bytes()).astype(int)
                (tmp_path / "shown.toml").write_text(client.get(f"/api/session/{sid}/scene.toml").text)
                assert np.abs(frame - eight_bit(tmp_path / "shown.toml")).max() <= 1


def test_sessions_are_apart(client, scene):
    a, b = open_session(client), open_session(client)
    with client.websocket_connect(f"{WS}/ws?session={a}") as ws:
        ws.receive_bytes()
        ws.send_json({"op": "set", "path": SHININESS, "value": 80.0})
        ws.receive_bytes()
    assert np.array_equal(decode(client.get(f"/api/session/{b}/frame.png").content), eight_bit(scene))
    assert not np.array_equal(decode(client.get(f"/api/session/{a}/frame.png").content), eight_bit(scene))
    assert "shininess = 80.0" in client.get(f"/api/session/{a}/scene.toml").text


def test_token_is_enforced(scene):
    with TestClient(make_app(scene, token="secret"), base_url=LAB) as c:
        assert c.get("/").status_code == 403
        assert c.post("/api/session").status_code == 403
        assert c.get("/?token=wrong").status_code == 403
        assert c.get("/?token=secret").status_code == 200  # and sets the cookie the page's requests carry
        assert c.post("/api/session").status_code == 200
    with TestClient(make_app(scene, token="secret"), base_url=LAB) as c:
        with pytest.raises(WebSocketDisconnect) as refused:
            with c.websocket_connect(f"{WS}/ws?session=x") as ws:
                ws.receive_json()
        assert refused.value.code == 1008


@pytest.mark.parametrize("host", ["127.0.0.1:8000", "localhost:8000", "[::1]:8000", "127.0.0.1"])
def test_the_machines_own_names_are_answered(scene, host):
    with TestClient(make_app(scene), base_url=f"http://{host}") as c:
        assert c.post("/api/session", headers={"Origin": f"http://{host}"}).status_code == 200


def test_another_host_name_is_refused(scene):
    """A page at evil.example whose name a DNS rebinding points at 127.0.0.1 reaches the lab
    with its own name as the Host: refused, as Jupyter refuses it."""
    with TestClient(make_app(scene), base_url="http://evil.example:8000") as c:
        answer = c.post("/api/session", headers={"Origin": "http://evil.example:8000"})
        assert answer.status_code == 403 and "127.0.0.1" in answer.json()["error"]
        assert c.get("/").status_code == 403
        with pytest.raises(WebSocketDisconnect) as refused:
            with c.websocket_connect("ws://evil.example:8000/ws?session=x") as ws:
                ws.receive_json()
        assert refused.value.code == 1008


def test_another_sites_page_cannot_drive_the_lab(scene):
    """A websocket or a state-changing request whose Origin is another site's is refused; the
    lab's own page (same origin) and clients that send no Origin are answered."""
    with TestClient(make_app(scene), base_url=LAB) as c:
        assert c.post("/api/session", headers={"Origin": "http://evil.example"}).status_code == 403
        sid = c.post("/api/session", headers={"Origin": LAB}).json()["session"]
        assert c.post("/api/session").status_code == 200
        with pytest.raises(WebSocketDisconnect) as refused:
            with c.websocket_connect(f"{WS}/ws?session={sid}", headers={"Origin": "http://evil.example"}) as ws:
                ws.receive_bytes()
        assert refused.value.code == 1008
        with c.websocket_connect(f"{WS}/ws?session={sid}", headers={"Origin": LAB}) as ws:
            assert ws.receive_bytes()[:4] == b"\x89PNG"


def test_a_lab_served_on_every_interface_answers_any_name_but_only_its_own_pages(scene):
    with TestClient(make_app(scene, host="0.0.0.0"), base_url="http://192.0.2.7:8000") as c:
        assert c.post("/api/session", headers={"Origin": "http://192.0.2.7:8000"}).status_code == 200
        assert c.post("/api/session", headers={"Origin": "http://evil.example"}).status_code == 403


def test_each_slider_steps_by_a_round_share_of_its_values(scene):
    """One arrow key moves a value by a step natural to it: a shininess or a cutoff by 1, a
    colour by 0.01, an attenuation by a hundredth of its span, a position by a round share."""
    controls = lab_controls.paths(scene)
    assert controls["objects.0.material.shininess"]["step"] == 1.0
    assert controls["lights.0.spot_cutoff"]["step"] == 1.0
    assert controls["objects.0.material.diffuse"]["step"] == 0.01
    assert controls["lights.0.linear_attenuation"]["step"] == 0.01
    assert controls["lights.0.quadratic_attenuation"]["step"] == 0.001
    position = controls["lights.0.position"]
    assert position["step"] == 10.0 ** np.floor(np.log10((position["max"] - position["min"]) / 100))


def test_a_scene_given_as_data_is_named_the_scene():
    with pytest.raises(phongfit.SceneError, match="^the scene: lights\\[0\\]"):
        phongfit.load_scene({"lights": [{"positon": [0, 0, 1, 1]}], "objects": []})


def test_the_camera_is_a_control(client, scene):
    """gluLookAt's eye and gluPerspective's fovy set from the page: the frame is the render of
    the scene with that camera, and an eye on the point looked at is refused in one line."""
    sid = open_session(client)
    with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
        ws.receive_bytes()
        ws.send_json({"op": "set", "path": "camera.eye", "value": [3.0, 2.0, 9.0]})
        ws.receive_bytes()
        ws.send_json({"op": "set", "path": "camera.fovy", "value": 45.0})
        frame = decode(ws.receive_bytes())
        ws.send_json({"op": "set", "path": "camera.eye", "value": [0.0, 0.0, 0.0]})
        refused = ws.receive_json()
    data = phongfit.scene_to_dict(scene)
    data["camera"].update(eye=[3.0, 2.0, 9.0], fovy=45.0)
    assert np.abs(frame.astype(int) - eight_bit(phongfit.load_scene(data))).max() <= 1
    assert refused["type"] == "error" and "camera" in refused["message"]


def test_a_light_is_marked_where_it_projects_and_dragged_at_its_depth(tmp_path):
    """The spot over the floor is marked where gluPerspective·gluLookAt put its position; dragged
    to (0.3, 0.6) of the image, it is marked there, at its depth in eye space as before, and the
    frame is the render of the scene with the light there."""
    root = pathlib.Path(__file__).parents[1]
    scene = phongfit.load_scene(root / "examples" / "spot_on_floor.toml")
    camera = scene.camera
    clip = camera.projection_matrix() @ camera.view_matrix() @ np.append(scene.lights[0].position, 1.0)
    expected = ((clip[0] / clip[3] + 1) / 2, (1 - clip[1] / clip[3]) / 2)
    with TestClient(make_app(scene), base_url=LAB) as client:
        sid = open_session(client)
        with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
            ws.receive_bytes()
            ws.send_json({"op": "watch_lights"})
            (marker,) = ws.receive_json()["markers"]
            ws.send_json({"op": "drag_light", "light": 0, "x": 0.3, "y": 0.6})
            (moved,) = ws.receive_json()["markers"]
            frame = decode(ws.receive_bytes())
        (tmp_path / "shown.toml").write_text(client.get(f"/api/session/{sid}/scene.toml").text)
    state = phongfit.load_scene(tmp_path / "shown.toml")
    assert marker["light"] == 0 and np.allclose([marker["x"], marker["y"]], expected)
    assert np.allclose([moved["x"], moved["y"]], [0.3, 0.6])
    depth = lambda s: (s.camera.view_matrix() @ np.append(s.lights[0].position, 1.0))[2]
    assert np.isclose(depth(state), depth(scene))
    assert np.abs(frame.astype(int) - eight_bit(state)).max() <= 1


def test_lights_and_objects_are_added_and_removed_from_the_page(tmp_path):
    """A light is added with GL's lowest free index and an object at the point looked at; each
    comes with the page's controls made anew and a frame that is the render of the new scene;
    each is removed again; a ninth light is refused in one line."""
    scene = internals.with_camera(phongfit.default_scene(), {"width": 48, "height": 48})
    with TestClient(make_app(scene), base_url=LAB) as client:
        sid = open_session(client)
        with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
            ws.receive_bytes()
            titles = []
            for op in ({"op": "add_light"}, {"op": "add_object"}):
                ws.send_json(op)
                titles.append([g["title"] for g in ws.receive_json()["controls"]])
                frame = decode(ws.receive_bytes())
            (tmp_path / "added.toml").write_text(client.get(f"/api/session/{sid}/scene.toml").text)
            added = phongfit.load_scene(tmp_path / "added.toml")
            ws.send_json({"op": "remove_light", "light": 1})
            after_light = [g["title"] for g in ws.receive_json()["controls"]]
            ws.receive_bytes()
            ws.send_json({"op": "remove_object", "object": "sphere1"})
            after_object = [g["title"] for g in ws.receive_json()["controls"]]
            removed = decode(ws.receive_bytes())
    full = phongfit.scene_to_dict(scene)
    full["lights"] = [{"index": i, "position": [0.0, 0.0, 1.0, 0.0]} for i in range(8)]
    with pytest.raises(phongfit.SceneError, match="all 8 of GL's lights are in use"):
        lab_session.Session(phongfit.load_scene(full)).add_light()
    assert "GL_LIGHT1" in titles[0] and "object sphere1" in titles[1]
    assert [light.index for light in added.lights] == [0, 1] and added.objects[1].name == "sphere1"
    assert np.abs(frame.astype(int) - eight_bit(added)).max() <= 1
    assert "GL_LIGHT1" not in after_light and "object sphere1" not in after_object
    assert np.abs(removed.astype(int) - eight_bit(scene)).max() <= 1


def test_code_and_toml_are_the_state(client, scene):
    sid = open_session(client)
    with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
        ws.receive_bytes()
        ws.send_json({"op": "set", "path": "lights.0.frame", "value": "world"})
        ws.receive_bytes()
        ws.send_json({"op": "code"})
        text = ws.receive_json()["text"]
    init, display = text.split("void display(void)")
    assert "glLightModeli(GL_LIGHT_MODEL_TWO_SIDE, GL_TRUE);" in init
    assert "glLightfv(GL_LIGHT0, GL_POSITION, (GLfloat[]){50, 100, 30, 1});" in display  # after gluLookAt
    assert "glMaterialf(GL_FRONT_AND_BACK, GL_SHININESS, 10);" in display and "drawCylinder(10);" in display
    toml = client.get(f"/api/session/{sid}/scene.toml").text
    assert 'frame = "world"' in toml


def test_upload_goes_through_the_fits_checks(client, scene, tmp_path):
    sid = open_session(client)
    phongfit.write_image(tmp_path / "small.png", np.zeros((8, 8, 4)))
    answer = client.post(f"/api/session/{sid}/target?name=small.png", content=(tmp_path / "small.png").read_bytes())
    assert answer.status_code == 400
    assert answer.json()["error"] == "small.png: is (8, 8, 4); the scene renders (256, 256, 3 or 4)"
    assert client.post(f"/api/session/{sid}/target?name=x.txt", content=b"x").status_code == 400
    big = client.post(f"/api/session/{sid}/target?name=big.png", content=b"\0" * (MAX_UPLOAD_BYTES + 1))
    assert big.status_code == 413
    phongfit.write_image(tmp_path / "t.png", phongfit.render(scene))
    good = client.post(f"/api/session/{sid}/target?name=t.png", content=(tmp_path / "t.png").read_bytes())
    assert good.status_code == 200 and np.array_equal(decode(good.content)[..., :3], eight_bit(scene)[..., :3])


@pytest.mark.slow
def test_fit_streams_its_steps_and_recovers_the_change(client, scene):
    sid = open_session(client)
    with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
        ws.receive_bytes()
        data = phongfit.scene_to_dict(scene)
        data["objects"][0]["material"]["shininess"] = 30.0
        with tempfile.TemporaryDirectory() as folder:
            phongfit.write_image(f"{folder}/t.exr", phongfit.render(phongfit.load_scene(data)))
            with open(f"{folder}/t.exr", "rb") as f:
                client.post(f"/api/session/{sid}/target?name=t.exr", content=f.read())
        ws.send_json({"op": "fit", "free": ["objects.cylinder.material.shininess"]})
        assert ws.receive_json()["type"] == "fit_started"
        messages = [ws.receive_json()]
        while messages[-1]["type"] == "fit_step":
            messages.append(ws.receive_json())
        done = messages[-1]
        assert done["type"] == "fit_done" and len(messages) > 1
        (row,) = done["rows"]
        assert row["value"] == pytest.approx(30.0, rel=1e-3) and row["stderr"] >= 0
        assert done["psnr"] > 40


@pytest.mark.slow
def test_fit_sends_each_step_as_the_solver_takes_it(scene, monkeypatch):
    # under live_steps each cost comes from XLA's call back during the solve, not replayed from the
    # solver's state after it (`_replay`), and the costs are the replayed ones
    import traceback

    from phongfit.tools.lab import server

    data = phongfit.scene_to_dict(scene)
    data["objects"][0]["material"]["shininess"] = 25.0
    target = phongfit.render(phongfit.load_scene(data))[..., :3]
    free = ["objects.cylinder.material.shininess"]
    replayed = []
    phongfit.fit(scene, target, free, verbose=lambda step, cost: replayed.append((step, cost)))
    from_replay, messages = [], []
    step = server.FitRun.step

    def noted(run, *step_and_cost):
        from_replay.append(any(f.name == "run" and f.filename.endswith("_solve.py") for f in traceback.extract_stack()))
        step(run, *step_and_cost)

    monkeypatch.setattr(server.FitRun, "step", noted)
    server.FitRun(scene, target, free, None, messages.append).thread.join(300)
    steps = [(m["step"], m["cost"]) for m in messages if m["type"] == "fit_step"]
    assert messages[-1]["type"] == "fit_done" and len(steps) > 2 and not any(from_replay)
    assert [k for k, _ in steps] == [k for k, _ in replayed]
    assert [c for _, c in steps] == pytest.approx([c for _, c in replayed], rel=1e-6)


def test_command_prints_its_url_and_refuses_a_busy_port(tmp_path):
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    with pytest.raises(SystemExit):
        internals.main(["lab", "--help"])
    done = subprocess.run(
        [sys.executable, "-m", "phongfit", "lab", "--no-browser", "--port", str(port)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    taken.close()
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        f"phongfit lab: error: --port: cannot listen on 127.0.0.1:{port} (Address already in use); "
        "choose another --port, or 0 for a free one"
    ]


def test_latency_benchmark_measures_both_changes():
    script = pathlib.Path(__file__).parents[1] / "benchmarks" / "lab_latency.py"
    done = subprocess.run([sys.executable, str(script), "--count", "3"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rows = {line.split("  ")[0]: line.split() for line in done.stdout.splitlines()[2:]}
    for name, target in (("lighting change", "50"), ("trackball turn", "150")):
        numbers = rows[name][2:5]
        assert all(float(x) > 0 for x in numbers[:2]) and numbers[2] == target


def test_command_off_loopback_carries_a_token_and_stops_on_ctrl_c():
    lab = subprocess.Popen(
        [sys.executable, "-m", "phongfit", "lab", "--no-browser", "--host", "0.0.0.0", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url = lab.stdout.readline().strip()
        assert url.startswith("http://0.0.0.0:") and "/?token=" in url
        port, token = url.split(":")[2].split("/")[0], url.split("token=")[1]
        assert len(token) >= 24
        assert lab.stdout.readline().startswith("serving the built-in ShadedCylinder")
        base = f"http://127.0.0.1:{port}/"
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(base, timeout=30)
        assert refused.value.code == 403
        with urllib.request.urlopen(f"{base}?token={token}", timeout=30) as page:
            assert page.status == 200
    finally:
        lab.send_signal(signal.SIGINT)
        _, stderr = lab.communicate(timeout=60)
    assert lab.returncode in (0, 130)
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) <= 1


def test_sensitivity_and_hidden_change(client, scene):
    sid = open_session(client)
    with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
        ws.receive_bytes()
        maps = {}
        for free in ("objects.cylinder.material.shininess", "lights.0.diffuse"):
            ws.send_json({"op": "sensitivity", "free": free})
            maps[free] = ws.receive_json()
        ws.send_json({"op": "hidden"})
        target = ws.receive_json()
        ws.send_json({"op": "fit", "free": "not a list"})
        refused = ws.receive_json()
    red = lambda p: ((p[..., 0] > 200) & (p[..., 2] < 120)).any()
    blue = lambda p: ((p[..., 2] > 200) & (p[..., 0] < 120)).any()
    # (n.h)^s only falls as s grows (n.h < 1): blue alone; a brighter light only brightens: red alone
    shininess, diffuse = (decode(base64.b64decode(maps[f]["png"])) for f in maps)
    assert shininess.shape[:2] == (256, 256) and blue(shininess) and not red(shininess)
    assert red(diffuse) and not blue(diffuse)
    assert target["type"] == "target" and target["hidden"] is True and "values" not in target
    assert not np.array_equal(decode(base64.b64decode(target["png"])), eight_bit(scene)[..., :3])
    assert refused == {"type": "error", "message": "tick at least one value to fit"}


def test_a_hidden_change_may_be_any_group_explain_names_and_shows():
    """Over draws, the hidden change reaches other lights and objects than the first, a spot and
    an attenuation, as explain's groups do; each shows in the image and stays in GL's ranges."""
    from phongfit.tools.lab.hidden import VISIBLE, hidden_change

    raised = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 0.0, 1.0]]
    scene = phongfit.load_scene(
        {
            "camera": {"eye": [0.0, -4.0, 9.0], "width": 24, "height": 24},
            "lights": [
                {"frame": "world", "position": [2.0, -2.0, 5.0, 1.0], "linear_attenuation": 0.05},
                {
                    "frame": "world",
                    "position": [0.0, 0.0, 5.0, 1.0],
                    "spot_direction": [0.0, 0.0, -1.0],
                    "spot_cutoff": 40.0,
                    "diffuse": [0.8, 0.8, 0.8, 1.0],  # GL_LIGHT1's default is black
                    "specular": [0.5, 0.5, 0.5, 1.0],
                },
            ],
            "objects": [
                {
                    "name": "ball",
                    "mesh": {"primitive": "sphere"},
                    "model_matrix": raised,
                    "material": {"specular": [0.5, 0.5, 0.5, 1.0], "shininess": 20.0},
                },
                {"name": "floor", "mesh": {"primitive": "plane", "size": [6.0, 6.0], "subdivisions": 12}},
            ],
        }
    )
    seen, rng, before = set(), np.random.default_rng(0), phongfit.render(scene)
    for _ in range(60):
        group, values, image = hidden_change(scene, rng)
        seen.add(group)
        assert np.abs(image - before).max() > VISIBLE
        for path, value in values.items():
            if path.endswith(("diffuse", "specular", "ambient")):
                assert np.all((0 <= value) & (value <= 1)), (path, value)
            if path.endswith(("shininess", "spot_exponent")):
                assert 0 <= value <= 128
    names = " ".join(seen)
    for part in ("lights.1", "objects.floor", "spot", "attenuation", "shininess", "position"):
        assert part in names, (part, sorted(seen))


@pytest.mark.slow
def test_quiz_runs_from_the_page_with_its_renders(client, scene):
    from phongfit.tools import quiz

    sid = open_session(client)
    with client.websocket_connect(f"{WS}/ws?session={sid}") as ws:
        ws.receive_bytes()
        ws.send_json({"op": "quiz"})
        answer = ws.receive_json()
    assert answer["type"] == "quiz"
    answers = answer["answers"]  # Q1's four highlight changes, Q2, Q3
    assert len(answers) == 6 and all(a["text"].startswith("Q") and "  expected: " in a["text"] for a in answers)
    images = [
        {i["caption"]: decode(base64.b64decode(i["png"]))[..., :3].astype(int) for i in a["images"]} for a in answers
    ]
    assert [len(i) for i in images] == [3, 3, 3, 3, 6, 8]
    before = eight_bit(quiz.highlight_scene(scene))[..., :3]
    for change in images[:4]:
        shown, target, answered = change.values()
        assert np.array_equal(shown, before) and np.abs(answered - shown).max() > 10  # the answer's change shows
        assert np.abs(answered - target).mean() < 0.5 * np.abs(shown - target).mean()  # and makes the target
    # normals by M instead of M^-T: wrong under the scale and the shear, the same under a rotation
    normals = list(images[5].values())
    differences = [np.abs(right - wrong).max() for right, wrong in zip(normals[::2], normals[1::2])]
    assert differences[0] > 20 and differences[1] > 20 and differences[2] <= 1


def test_the_colour_material_mode_and_face_are_controls_and_render_the_colours():
    """A mesh with vertex colours gets glColorMaterial's mode (with "off") and face as choices;
    each frame is phongfit's render of the edited scene, "off" the key left out."""
    colors = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0]]
    data = {
        "camera": {"width": 32, "height": 32},
        "objects": [{"mesh": {"primitive": "plane", "colors": colors}, "material": {"diffuse": [0.5, 0.5, 0.5, 1]}}],
    }
    session = lab_session.Session(phongfit.load_scene(data))
    mode, face = session.controls["objects.0.color_material"], session.controls["objects.0.color_material_face"]
    assert mode["value"] == "off" and "diffuse" in mode["options"] and not mode["geometry"]
    assert face["options"] == ["front_and_back", "front", "back"]
    plain = session.frame()
    session.set("objects.0.color_material", "ambient_and_diffuse")
    painted = session.frame()
    data["objects"][0]["color_material"] = "ambient_and_diffuse"
    assert np.array_equal(painted, eight_bit(phongfit.load_scene(data)))
    assert not np.array_equal(painted, plain)
    session.set("objects.0.color_material", "off")
    assert "color_material" not in phongfit.scene_to_dict(session.scene)["objects"][0]
    assert np.array_equal(session.frame(), plain)
