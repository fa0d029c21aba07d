"""Ctrl-C at any moment: `phongfit fit` sent SIGINT at random delays exits 130 saying what it wrote
(each output it names whole, no other file, no temporary file), or, when the signal comes after
its work, exits 0 with every output whole. Never a crash, a traceback or death by the signal."""

import json
import pathlib
import random
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import phongfit

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHININESS = "objects.cylinder.material.shininess"
OUTPUTS = {"-o": "fitted.toml", "--report": "report.json", "--plot": "plot.png", "--render": "render.png"}
TRIES = 6  # 20 of 20 were measured (see the report of issue 14); six keep the test to minutes


def make_problem(folder: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """A 24x24 ShadedCylinder and a float target of it with shininess 25, in `folder`."""
    scene = phongfit.load_scene(pathlib.Path(phongfit.__file__).parent / "scenes" / "shaded_cylinder.toml")
    data = phongfit.scene_to_dict(scene)
    data["camera"].update(width=24, height=24)
    path = folder / "scene.json"
    path.write_text(json.dumps(data))
    _, render_fn = phongfit.parametrize(phongfit.load_scene(path), [SHININESS])
    target = phongfit.write_image(folder / "target.exr", np.asarray(render_fn({SHININESS: np.float32(25.0)})))
    return path, target


@pytest.fixture(scope="module")
def problem(tmp_path_factory):
    return make_problem(tmp_path_factory.mktemp("interrupt"))


def run(problem, folder: pathlib.Path, delay: float | None) -> tuple[int, str, float]:
    """`phongfit fit` writing every output into `folder`, sent SIGINT `delay` seconds after
    phongfit._cli was imported (seen through -X importtime; before then, the interpreter's start and
    `import phongfit` are the package's, not the command's): (exit status, last stderr line, seconds
    from that import to the exit)."""
    scene, target = problem
    outputs = [str(a) for flag, name in OUTPUTS.items() for a in (flag, folder / name)]
    command = [sys.executable, "-X", "importtime", "-m", "phongfit", "fit", str(scene), "--target", str(target)]
    command += ["--free", SHININESS, "--starts", "1", *outputs]
    child = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines, started = [], threading.Event()

    def drain():
        for line in child.stderr:
            lines.append(line.rstrip("\n"))
            if line.rstrip().endswith(" phongfit._cli"):
                started.set()
        started.set()

    reader = threading.Thread(target=drain)
    reader.start()
    started.wait()
    start = time.perf_counter()
    if delay is not None:
        time.sleep(delay)
        child.send_signal(signal.SIGINT)
    status = child.wait(timeout=600)
    elapsed = time.perf_counter() - start
    reader.join()
    return status, next((x for x in reversed(lines) if not x.startswith("import time:")), ""), elapsed


def whole(path: pathlib.Path) -> None:
    """Raise unless `path` is a complete output of its kind."""
    if path.suffix == ".toml":
        phongfit.load_scene(path)
    elif path.suffix == ".json":
        json.loads(path.read_text())
    else:
        phongfit.read_image(path)


def check_outcome(folder: pathlib.Path, status: int, last: str) -> str:
    """That the run ended as a Ctrl-C may end it; which way."""
    present = sorted(p.name for p in folder.iterdir())
    if status == 0:
        assert present == sorted(OUTPUTS.values()), present
        written = present
    else:
        assert status == 130, (status, last)
        prefix = "phongfit fit: interrupted; "
        assert last.startswith(prefix), last
        said = last.removeprefix(prefix)
        if said == "nothing was written":
            written = []
        else:
            assert said.startswith("wrote only ") and said.endswith(", each whole"), said
            written = sorted(pathlib.Path(p).name for p in said[len("wrote only ") : -len(", each whole")].split(", "))
        assert present == written, (present, said)
    for name in written:
        whole(folder / name)
    return "finished" if status == 0 else f"interrupted, {len(written)} written"


@pytest.mark.slow
@pytest.mark.usefixtures("cache_off")  # every run as long as the one measured: each compiles all it runs
def test_ctrl_c_at_random_moments_exits_130_and_leaves_whole_files(problem, tmp_path):
    """SIGINT at delays uniform from 0 to past the end of a run (its length measured first)."""
    folder = tmp_path / "measured"
    folder.mkdir()
    status, last, length = run(problem, folder, None)
    assert status == 0, last
    check_outcome(folder, status, last)
    outcomes = []
    delays = random.Random(0)
    for trial in range(TRIES):
        delay = delays.uniform(0, 1.1 * length)
        folder = tmp_path / str(trial)
        folder.mkdir()
        status, last, _ = run(problem, folder, delay)
        outcomes.append((round(delay, 2), check_outcome(folder, status, last)))
    print(outcomes)
    assert any(outcome != "finished" for _, outcome in outcomes)
