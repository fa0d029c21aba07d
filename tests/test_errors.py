"""One vocabulary of errors: what phongfit refuses is a `PhongfitError` (a `ValueError`), either a
`SceneError`, naming a file, or an `ArgumentError`, naming a Python argument, and never both; no
user's mistake inside the scene's own code is a bare `ValueError`."""

import pytest

import phongfit


def test_scene_and_argument_errors_are_sibling_phongfit_errors():
    scene_error = phongfit.SceneError("s.toml", "camera.fovy", "must be in (0, 180)")
    argument_error = phongfit.ArgumentError("free", "x.0", "unknown parameter")
    for error in (scene_error, argument_error):
        assert isinstance(error, phongfit.PhongfitError) and isinstance(error, ValueError)
    assert not isinstance(argument_error, phongfit.SceneError)
    assert not isinstance(scene_error, phongfit.ArgumentError)
    assert (str(scene_error), scene_error.source, scene_error.key) == (
        "s.toml: camera.fovy: must be in (0, 180)",
        "s.toml",
        "camera.fovy",
    )
    assert (str(argument_error), argument_error.argument, argument_error.message) == (
        "free: x.0: unknown parameter",
        "free",
        "unknown parameter",
    )
    assert str(phongfit.SceneError("s.toml", "", "the file is empty")) == "s.toml: the file is empty"
    assert argument_error.with_flag({}) == "--free: x.0: unknown parameter"


def test_save_scene_refuses_a_suffix_as_load_scene_does(tmp_path):
    path = tmp_path / "scene.yaml"
    path.write_text("camera: {}\n")
    with pytest.raises(phongfit.SceneError) as read:
        phongfit.load_scene(path)
    with pytest.raises(phongfit.SceneError) as written:
        phongfit.save_scene(phongfit.default_scene(), path, force=True)
    assert str(written.value) == str(read.value) == f"{path}: a scene file ends in .toml or .json"
    assert written.value.source == str(path) and path.read_text() == "camera: {}\n"


def test_a_bad_frame_is_an_argument_error_naming_it():
    scene = phongfit.default_scene()
    with pytest.raises(phongfit.ArgumentError) as caught:
        scene.with_light_frame(0, "object")
    assert caught.value.argument == "frame" and str(caught.value) == "frame: must be one of eye, world; got 'object'"
