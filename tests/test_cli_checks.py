"""Every file a command names is checked before any work: a bad output (a missing folder, a suffix
its writer does not take) or a bad input (missing, a folder, empty, of a format its reader does
not take) gives exit status 2 and one line on stderr that names it, writes nothing, and is found
before jax (or optimistix, trimesh, matplotlib) is imported. Also --version and fit --render."""

import importlib.metadata
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import phongfit
from phongfit import internals

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENE = str(pathlib.Path(phongfit.__file__).parent / "scenes" / "shaded_cylinder.toml")
SHININESS = "objects.cylinder.material.shininess"
HEAVY = ("jax", "optimistix", "trimesh", "matplotlib")

# `phongfit ARGS` for each case, in a fresh process (`import phongfit` imports nothing until a
# name is used), so that what main() itself imports shows: one JSON line per case
LIGHT = """
import contextlib, io, json, sys
from phongfit._cli import main
for args in json.loads(sys.argv[1]):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(args)
        except SystemExit as exit:
            status = exit.code
    heavy = [m for m in json.loads(sys.argv[2]) if m in sys.modules]
    print(json.dumps([status, out.getvalue(), err.getvalue(), heavy]))
"""


def light(folder: pathlib.Path, cases: list[list[str]]) -> list[tuple[int, str, str, list[str]]]:
    """(exit status, stdout, stderr, heavy modules imported so far) of each case, run in order in
    one process, in `folder`."""
    source = str(pathlib.Path(phongfit.__file__).parents[1])  # this phongfit, whatever the folder
    done = subprocess.run(
        [sys.executable, "-c", LIGHT, json.dumps(cases), json.dumps(HEAVY)],
        cwd=folder,
        env={**os.environ, "PYTHONPATH": source},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    return [tuple(json.loads(line)) for line in done.stdout.splitlines()]


def folder_state(folder: pathlib.Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_every_command_refuses_bad_files_before_any_work(tmp_path):
    (tmp_path / "empty.toml").write_bytes(b"")
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "scene.yaml").write_text("camera: {}\n")
    (tmp_path / "text.png").write_text("not an image, but long enough to be one\n")
    (tmp_path / "folder.toml").mkdir()
    (tmp_path / "folder.png").mkdir()
    (tmp_path / "file").write_text("a file where a folder should be\n")
    fit = ["fit", SCENE, "--free", SHININESS, "--target"]
    # (arguments, the file the one line names)
    cases = [
        (["render", SCENE, "-o", "nodir/f.png"], "nodir/f.png"),
        (["render", SCENE, "-o", "f.plot"], "f.plot"),
        (["render", "scene.yaml", "-o", "f.png"], "scene.yaml"),
        (["render", "folder.toml", "-o", "f.png"], "folder.toml"),
        (["demo", "-o", "nodir/f.png"], "nodir/f.png"),
        (["demo", "-o", "f.jpg"], "f.jpg"),
        ([*fit, "target.png"], "target.png"),
        ([*fit, "empty.png"], "empty.png"),
        ([*fit, "text.png"], "text.png"),
        (["fit", "missing.toml", "--free", SHININESS], "missing.toml"),
        (["fit", SCENE, "-o", "f.yaml"], "f.yaml"),
        (["fit", SCENE, "-o", "nodir/f.toml"], "nodir/f.toml"),
        (["fit", SCENE, "--plot", "f.plot"], "f.plot"),
        (["fit", SCENE, "--plot", "nodir/f.png"], "nodir/f.png"),
        (["fit", SCENE, "--report", "nodir/r.json"], "nodir/r.json"),
        (["fit", SCENE, "--report", "file/r.json"], "file/r.json"),
        (["fit", SCENE, "--render", "f.jpg"], "f.jpg"),
        (["fit", SCENE, "--render", "folder.png"], "folder.png"),
        (["fit", SCENE, "--scene", "empty.toml"], "empty.toml"),
        (["explain", SCENE, "text.png"], "text.png"),
        (["explain", "empty.toml", "target.png"], "empty.toml"),
        (["check-grads", "scene.yaml", "--free", SHININESS], "scene.yaml"),
        (["sensitivity", SCENE, "-o", "g.jpg"], "g.jpg"),
        (["sensitivity", SCENE, "-o", "g.png", "--json", "nodir/e.json"], "nodir/e.json"),
        (["sensitivity", "missing.json", "-o", "g.png"], "missing.json"),
        (["bench", "--json", "nodir/b.json"], "nodir/b.json"),
        (["bench", "--json", "b.txt"], "b.txt"),
    ]
    before = folder_state(tmp_path)
    results = light(tmp_path, [args for args, _ in cases])
    for (args, named), (status, out, err, heavy) in zip(cases, results):
        assert status == 2, (args, err)
        assert len(err.splitlines()) == 1 and f"{named}: " in err and "Traceback" not in err, (args, err)
        assert out == "" and heavy == [], (args, out, heavy)
    assert folder_state(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["folder.png", "folder.toml", *before])


def test_version_is_the_package_metadata_and_imports_nothing_heavy(tmp_path):
    [(status, out, err, heavy)] = light(tmp_path, [["--version"]])
    assert (status, out, err, heavy) == (0, f"phongfit {importlib.metadata.version('phongfit')}\n", "", [])


def test_an_unknown_solver_is_refused_in_one_line(tmp_path, capsys):
    target = phongfit.write_image(tmp_path / "target.png", np.zeros((8, 8, 3)))
    status = internals.main(["fit", SCENE, "--free", SHININESS, "--target", str(target), "--solver", "newton"])
    err = capsys.readouterr().err
    assert status == 2 and len(err.splitlines()) == 1 and "--solver" in err and "gauss-newton" in err, err


def test_fit_writes_the_fitted_render(tmp_path, capsys):
    """--render writes the fitted scene rendered, as `phongfit render` of the fitted scene would;
    an unconverged fit names it among what it did not write."""
    data = phongfit.scene_to_dict(phongfit.load_scene(SCENE))
    data["camera"].update(width=24, height=24)
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(data))
    _, render_fn = phongfit.parametrize(phongfit.load_scene(scene), [SHININESS])
    target = phongfit.write_image(tmp_path / "target.exr", np.asarray(render_fn({SHININESS: np.float32(25.0)})))
    fit = ["fit", str(scene), "--target", str(target), "--free", SHININESS, "--solver", "gauss-newton", "--starts", "1"]
    outputs = ["-o", str(tmp_path / "fitted.toml"), "--render", str(tmp_path / "fitted.exr")]
    assert internals.main([*fit, "--max-steps", "1", *outputs]) == 1
    assert f"{tmp_path / 'fitted.exr'}" in capsys.readouterr().err and not (tmp_path / "fitted.exr").exists()
    assert internals.main([*fit, *outputs]) == 0, capsys.readouterr().err
    rendered = phongfit.read_image(tmp_path / "fitted.exr")
    fitted = phongfit.render(phongfit.load_scene(tmp_path / "fitted.toml"))
    np.testing.assert_allclose(rendered, np.asarray(fitted), atol=1e-6)
    assert phongfit.load_scene(tmp_path / "fitted.toml").objects[0].material.shininess == pytest.approx(25.0, rel=1e-3)


def test_a_bad_free_path_is_refused_before_the_fit_is_announced(tmp_path):
    target = str(ROOT / "data_synthetic" / "shaded_cylinder" / "base.exr")
    ((status, out, err, _),) = light(tmp_path, [["fit", SCENE, "--target", target, "--free", "lights.0.positon"]])
    assert status == 2 and out == ""
    assert err.strip().endswith("(did you mean 'position'?)") and len(err.strip().splitlines()) == 1


def test_the_default_starts_are_said_alike_in_the_help_and_the_docs(tmp_path):
    ((status, out, _, _),) = light(tmp_path, [["fit", "--help"]])
    said = " ".join(out.split())
    assert status == 0 and "default: 8 with a positional light's position free, else 1" in said
    docs = " ".join((ROOT / "docs" / "fitting.md").read_text().split())
    assert "by default 8 with a positional light's position free, else 1" in docs
