"""A cold fit's start: what `import phongfit` imports, and the persistent compilation cache that
the command turns on (each run in a fresh process, as a user's would be)."""

import os
import pathlib
import shutil
import subprocess
import sys

import pytest

import phongfit
from phongfit.internals import default_cache_folder

SRC = pathlib.Path(phongfit.__file__).parents[1]
CYLINDER = pathlib.Path(phongfit.__file__).parent / "scenes" / "shaded_cylinder.toml"
FREE = "objects.cylinder.material.shininess"


def _run(args: list[str], **env) -> subprocess.CompletedProcess:
    environment = {**os.environ, "PYTHONPATH": str(SRC), **env}
    out = subprocess.run([sys.executable, *args], env=environment, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return out


def test_import_leaves_out_what_only_some_calls_use():
    modules = ("trimesh", "scipy.spatial", "matplotlib", "skimage", "OpenImageIO")
    out = _run(["-c", f"import sys, phongfit; print([m for m in {modules!r} if m in sys.modules])"])
    assert out.stdout.strip() == "[]"


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A 32² ShadedCylinder scene file, and a target rendered with its shininess changed."""
    folder = tmp_path_factory.mktemp("small")
    scene = folder / "scene.toml"
    scene.write_text(CYLINDER.read_text().replace("width = 256", "width = 32").replace("height = 256", "height = 32"))
    changed = folder / "changed.toml"
    changed.write_text(scene.read_text().replace("shininess = 10.0", "shininess = 25.0"))
    target = phongfit.write_image(folder / "target.png", phongfit.render(phongfit.load_scene(changed)))
    return scene, target


def _entries(folder: pathlib.Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []


@pytest.mark.skipif(sys.platform != "linux", reason="the user cache folder is $XDG_CACHE_HOME's on Linux")
def test_the_command_caches_in_the_user_cache_folder_unless_off(small, tmp_path, monkeypatch):
    scene, target = small
    fit = ["-m", "phongfit", "fit", str(scene), "--target", str(target), "--free", FREE]
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    _run(fit, PHONGFIT_CACHE_DIR="off")
    assert not (tmp_path / "phongfit").exists()
    monkeypatch.delenv("PHONGFIT_CACHE_DIR")  # conftest's "off"
    _run(fit)
    assert any(name.endswith(".program") for name in _entries(tmp_path / "phongfit" / "jax" / "phongfit-programs"))


def _fit_twice(scene, target, folder) -> tuple[list[str], list[str]]:
    """A verbose fit's printed lines in two fresh processes with the cache in `folder`."""
    script = (
        "import sys, phongfit; print(phongfit.enable_compilation_cache()); "
        "r = phongfit.fit(sys.argv[1], sys.argv[2], ['lights.0.position'], verbose=True); "
        "print('values', r.values['lights.0.position'].tolist(), r.num_steps)"
    )
    run = lambda: _run(["-c", script, str(scene), str(target)], PHONGFIT_CACHE_DIR=str(folder)).stdout.splitlines()
    return run(), run()


@pytest.fixture(scope="module")
def fitted_twice(small, tmp_path_factory):
    """The folder of `_fit_twice`'s cache, and the two processes' lines."""
    folder = tmp_path_factory.mktemp("fitted") / "moved"
    return folder, *_fit_twice(*small, folder)


def test_a_second_process_loads_both_programs_from_the_folder(fitted_twice):
    """The exploration of the starts, and the solve that prints its steps (verbose): its steps
    are kept in the solver's state, not sent to Python, whose callbacks no cache keeps. The
    second process loads the traced programs from phongfit's store, and their compilations from
    JAX's cache, and fits the same values in the same steps."""
    folder, first, second = fitted_twice
    said = "(first run for this problem's structure)"
    assert first[0] == str(folder)
    assert first[1] == f"compiling the exploration of 8 starts {said}" and first[3] == f"compiling the solve {said}"
    assert first[2].startswith("  compiled in ") and first[4].startswith("  compiled in ")
    assert any(name.startswith("jit_call-") for name in _entries(folder))
    assert len([n for n in _entries(folder / "phongfit-programs") if n.endswith(".program")]) >= 3  # and the evaluation
    assert second[2].startswith("  loaded from the compilation cache in ")
    assert second[4].startswith("  loaded from the compilation cache in ")
    assert any(line.startswith("  step ") for line in second[5:])
    assert second[-1] == first[-1] and second[-1].startswith("values ")


def test_a_warm_fit_runs_no_program_but_its_own(small, tmp_path):
    """A second process's fit looks up in JAX's cache only the programs phongfit's store keeps
    (the exploration, the solve and the evaluation), and finds each: its host code picks among
    the starts and reads the results in NumPy, where each jax.numpy operation on an array would
    be a program of its own, lowered and looked up."""
    scene, target = small
    script = (
        "import collections, sys, jax, phongfit; counts = collections.Counter(); "
        "jax.monitoring.register_event_listener(lambda event, **_: counts.update([event])); "
        "phongfit.enable_compilation_cache(); phongfit.fit(sys.argv[1], sys.argv[2], ['lights.0.position']); "
        "print(counts['/jax/compilation_cache/cache_hits'], counts['/jax/compilation_cache/cache_misses'])"
    )
    run = lambda: _run(["-c", script, str(scene), str(target)], PHONGFIT_CACHE_DIR=str(tmp_path)).stdout.split()
    run()
    kept = [n for n in _entries(tmp_path / "phongfit-programs") if n.endswith(".program")]
    assert len(kept) == 3
    assert run() == [str(len(kept)), "0"]


def test_a_damaged_program_in_the_store_is_traced_again(small, fitted_twice, tmp_path):
    kept, first, _ = fitted_twice
    folder = shutil.copytree(kept, tmp_path / "damaged")
    for program in (folder / "phongfit-programs").iterdir():
        program.write_bytes(program.read_bytes()[:100])
    again, after = _fit_twice(*small, folder)
    assert again[-1] == after[-1] == first[-1]
    assert after[2].startswith("  loaded from the compilation cache in ")


@pytest.mark.parametrize("value", ["off", "0", "", " OFF "])
def test_the_variable_turns_the_cache_off(monkeypatch, value):
    monkeypatch.setenv("PHONGFIT_CACHE_DIR", value)
    assert default_cache_folder() is None
    assert phongfit.enable_compilation_cache() is None


def test_the_variable_moves_the_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("PHONGFIT_CACHE_DIR", str(tmp_path / "here"))
    assert default_cache_folder() == tmp_path / "here"


@pytest.mark.skipif(sys.platform != "linux", reason="the user cache folder is $XDG_CACHE_HOME's on Linux")
def test_the_default_folder_is_the_user_cache_folder(monkeypatch, tmp_path):
    monkeypatch.delenv("PHONGFIT_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_folder() == tmp_path / "phongfit" / "jax"
