"""In a notebook a render, a fit and a sensitivity show as pictures (IPython's `_repr_png_`),
and drawing them leaves matplotlib's backend as the user set it."""

import io

import matplotlib
import numpy as np
import PIL.Image
import pytest

import phongfit
from phongfit import internals

SHININESS = "objects.cylinder.material.shininess"


def picture(data: bytes) -> np.ndarray:
    assert data.startswith(b"\x89PNG\r\n\x1a\n")
    return np.asarray(PIL.Image.open(io.BytesIO(data)))


@pytest.fixture(scope="module")
def small():
    """The ShadedCylinder at 24x24, its render with shininess 25, and a fit to that render."""
    scene = internals.with_camera(phongfit.default_scene(), {"width": 24, "height": 24})
    truth = phongfit.scene_to_dict(scene)
    truth["objects"][0]["material"]["shininess"] = 25.0
    target = phongfit.render(truth)
    return scene, target, phongfit.fit(scene, target, [SHININESS], starts=1)


def test_a_render_is_an_array_that_shows_as_its_8_bit_png(small, tmp_path):
    scene, target, _ = small
    assert isinstance(target, np.ndarray) and isinstance(target, phongfit.Image)
    phongfit.write_image(tmp_path / "t.png", target)
    written = np.asarray(PIL.Image.open(tmp_path / "t.png"))
    np.testing.assert_array_equal(picture(target._repr_png_()), written)


def test_what_is_no_longer_an_image_shows_as_an_array(small):
    _, target, _ = small
    assert target[..., :3]._repr_png_() is not None
    assert target[0]._repr_png_() is None and target[..., 0]._repr_png_() is None
    assert (target > 0.5)._repr_png_() is None
    assert not isinstance(target.mean(), np.ndarray) and not isinstance(target.max(), np.ndarray)
    assert type(np.asarray(target)) is np.ndarray


def test_a_fit_shows_as_its_figure_of_the_target_it_compared(small, tmp_path):
    _, target, result = small
    np.testing.assert_array_equal(result.target, target[..., :3])
    assert "target" not in result.to_dict()
    shown = picture(result._repr_png_())
    assert shown.ndim == 3 and shown.shape[1] > 2 * shown.shape[0]  # four panels side by side
    written = picture(result.plot(tmp_path / "f.png").read_bytes())
    np.testing.assert_array_equal(shown, written)


def test_a_sensitivity_shows_as_its_figure(small, tmp_path):
    scene, _, _ = small
    result = phongfit.sensitivity(scene, [SHININESS])
    np.testing.assert_array_equal(picture(result._repr_png_()), picture(result.plot(tmp_path / "s.png").read_bytes()))


def test_drawing_leaves_the_users_matplotlib_backend(small, tmp_path):
    scene, _, result = small
    before = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        result._repr_png_()
        result.plot(tmp_path / "f.png")
        phongfit.sensitivity(scene, [SHININESS])._repr_png_()
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(before)
