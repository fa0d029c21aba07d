"""What each lighting value does to the image: ∂image/∂p for every free component p, by forward
mode, and how much of that change falls inside the specular highlight and how much outside it.

The image is a function I(p) of the free values (`parametrize`'s render_fn). One Jacobian-vector
product with the unit tangent e_k gives the whole image ∂I/∂p_k in one forward pass; the K
products share one linearisation and run together under `vmap`. Where a pixel is clamped at 0 or
1 its derivative is zero, as in the fit: the picture shows what a small change can move.

A parameter's effect on a region R is

    effect_R(p_k) = σ_k · mean over pixels x in R of Σ_c |∂I_c(x)/∂p_k|,

the mean change of R+G+B per pixel that a change of p_k by its typical scale σ_k makes (to first
order), so that effects of values in different units can be compared. The highlight is where the
specular term dominates its surroundings: the object pixels where what the specular terms add
to the image, S = R+G+B of I − I(light specular colours = 0) (after clamping, as displayed), is
at least half its maximum — the band at half maximum. ("Where S exceeds the other terms" would
be empty on the ShadedCylinder: its specular lobe peaks at S = 0.6 over 1.1 from the rest.)
The other object pixels are "elsewhere"; the background, which no lighting value changes, is
in neither.
"""

import dataclasses
import json
import os
import pathlib
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ._display import figure_png, write_figure
from ._io import atomic_write_text
from ._params import ImageModel, Parameter, parametrize
from ._scene import Scene
from ._state import Lighting
from ._transforms import Elementwise, Interval, UnitVector

_AXES = "xyz"
_CHANNELS = "rgb"


def default_free(scene: Scene) -> list[str]:
    """Every value that can change the image smoothly: for each light some object is lit by, its
    position and colours, its attenuation (positional lights) and its spot direction and exponent
    (spots; not the cutoff, whose derivative is zero wherever it exists); each object's ambient,
    diffuse and specular colours and shininess (and those its back material sets under TWO_SIDE);
    and the light-model ambient."""
    used = {index for obj in scene.objects for index in obj.lights}
    free = []
    for light in scene.lights:
        if light.index not in used:
            continue
        keys = ["position", "ambient", "diffuse", "specular"]
        keys += [] if light.directional else ["constant_attenuation", "linear_attenuation", "quadratic_attenuation"]
        keys += ["spot_direction", "spot_exponent"] if light.spot else []
        free += [f"lights.{light.index}.{key}" for key in keys]
    material_keys = ("ambient", "diffuse", "specular", "shininess")
    for obj in scene.objects:
        free += [f"objects.{obj.name}.material.{key}" for key in material_keys]
        if scene.light_model.two_side:
            free += [f"objects.{obj.name}.back_material.{key}" for key in material_keys if key in obj.back_keys]
    return free + ["light_model.ambient"]


def typical_scale(parameter: Parameter, value: np.ndarray) -> float:
    """σ: the size of a change that matters for this value. The solver's unit for colours (1),
    attenuation (k_i·d^i = 1 at the light's distance d) and positions (the power of two above the
    light's distance); 1 (a radian) for a direction; the value itself, at least 1, for shininess
    and spot exponent (a change that doubles the lobe's sharpness)."""
    transform = parameter.transform
    if isinstance(transform, Elementwise):
        return float(transform.scale)
    if isinstance(transform, UnitVector):
        return 1.0
    assert isinstance(transform, Interval)
    return max(float(np.abs(value).max()), 1.0)


def _component_names(path: str, size: int) -> list[str]:
    if size == 1:
        return [path]
    names = _AXES if path.endswith(("position", "spot_direction")) else _CHANNELS
    return [f"{path}.{names[k]}" for k in range(size)]


def _without_specular(lighting: Lighting) -> Lighting:
    """The same lighting with every light's specular colour (RGB) zero."""
    lights = tuple(dataclasses.replace(light, specular=light.specular.at[:3].set(0.0)) for light in lighting.lights)
    return dataclasses.replace(lighting, lights=lights)


@eqx.filter_jit
def _analyse(model: ImageModel, params: dict[str, Array]):
    """(I, ∂I/∂p_k for each component p_k of the free values (K, H, W, 4), and the image with the
    lights' specular colours zero): one linearisation, and its K tangent images under vmap."""
    image, tangent_image = jax.linearize(model, params)
    paths = [p.path for p in model.parameters]
    shapes = [params[path].shape for path in paths]
    offsets = np.cumsum([0, *(int(np.prod(shape)) for shape in shapes)])
    basis = jnp.eye(int(offsets[-1]), dtype=image.dtype)

    def along(e):
        return tangent_image(
            {path: e[a:b].reshape(shape) for path, shape, a, b in zip(paths, shapes, offsets[:-1], offsets[1:])}
        )

    return image, jax.vmap(along)(basis), model.renderer(_without_specular(model.with_params(params)))


@dataclasses.dataclass(frozen=True)
class Sensitivity:
    """∂image/∂p for each free component, in the scene file's units, with the regions its
    effects are measured on. `derivatives[k]` is ∂I/∂p_k, (H, W, 3) RGB; `labels[k]` names p_k
    (`lights.0.position.x`, `objects.cylinder.material.diffuse.r`, `...material.shininess`). In
    a notebook it shows as its `figure`."""

    source: str
    labels: tuple[str, ...]
    paths: tuple[str, ...]
    values: Float[np.ndarray, " K"]
    scales: Float[np.ndarray, " K"]
    image: Float[np.ndarray, "H W 4"]
    derivatives: Float[np.ndarray, "K H W 3"]
    highlight: Bool[np.ndarray, "H W"]
    elsewhere: Bool[np.ndarray, "H W"]

    def effect(self, region: Bool[np.ndarray, "H W"]) -> Float[np.ndarray, " K"]:
        """σ_k · mean over `region` of Σ_c |∂I_c/∂p_k| (0 for an empty region)."""
        if not region.any():
            return np.zeros(len(self.labels))
        return self.scales * np.abs(self.derivatives[:, region]).sum(-1).mean(-1)

    @property
    def effects(self) -> dict[str, dict[str, float]]:
        """label → {"value", "scale", "highlight", "elsewhere", "highlight_share"}: the mean
        effects on the two regions, and the fraction of Σ|∂I/∂p| over the image that lies in the
        highlight."""
        inside, outside = self.effect(self.highlight), self.effect(self.elsewhere)
        total = np.abs(self.derivatives).sum((-3, -2, -1))
        highlighted = np.abs(self.derivatives[:, self.highlight]).sum((-2, -1))
        share = np.where(total > 0, highlighted / np.where(total > 0, total, 1.0), 0.0)
        names = ("value", "scale", "highlight", "elsewhere", "highlight_share")
        columns = zip(self.labels, self.values, self.scales, inside, outside, share)
        return {label: dict(zip(names, map(float, numbers))) for label, *numbers in columns}

    def to_dict(self) -> dict:
        """The effects as JSON data, with the regions they are measured on (not the derivative
        images: `plot` draws them)."""
        return {
            "scene": self.source,
            "size": list(self.image.shape[:2]),
            "effect": "scale * mean over the region's pixels of |dR/dp| + |dG/dp| + |dB/dp|",
            "highlight": {
                "pixels": int(self.highlight.sum()),
                "definition": "object pixels where the specular terms add at least half their "
                "maximum (R+G+B) to the image",
            },
            "elsewhere": {"pixels": int(self.elsewhere.sum()), "definition": "the objects' other pixels"},
            "parameters": self.effects,
        }

    def plot(self, path: str | os.PathLike, force: bool = False, columns: int = 6) -> pathlib.Path:
        """Write `figure` as a PNG, atomically; an existing file is kept unless `force`."""
        return write_figure(self.figure(columns), path, force)

    def figure(self, columns: int = 6):
        """A matplotlib `Figure`: a grid of ∂(R+G+B)/∂p_k · σ_k, one labelled panel per
        component, in a diverging colour map with limits ±max|·| per panel (white: no change),
        the highlight outlined."""
        from matplotlib.figure import Figure

        count = len(self.labels) + 1
        columns = min(columns, count)
        rows = -(-count // columns)
        figure = Figure(figsize=(2.6 * columns, 2.7 * rows))
        axes = figure.subplots(rows, columns, squeeze=False)
        for ax in axes.flat:
            ax.axis("off")
        axes.flat[0].imshow(np.clip(self.image[..., :3], 0.0, 1.0))
        axes.flat[0].contour(self.highlight, levels=[0.5], colors="k", linewidths=0.6)
        axes.flat[0].set_title("image (highlight outlined)", fontsize=8)
        for ax, label, derivative, scale in zip(axes.flat[1:], self.labels, self.derivatives, self.scales):
            shown = scale * derivative.sum(-1)
            limit = max(float(np.abs(shown).max()), 1e-12)
            picture = ax.imshow(shown, cmap="RdBu_r", vmin=-limit, vmax=limit)
            ax.contour(self.highlight, levels=[0.5], colors="k", linewidths=0.4)
            ax.set_title(f"{label}\n×σ={scale:.3g}", fontsize=7)
            figure.colorbar(picture, ax=ax, fraction=0.046, pad=0.02).ax.tick_params(labelsize=6)
        figure.suptitle(f"σ·∂(R+G+B)/∂p of {self.source}", fontsize=10)
        figure.tight_layout()
        return figure

    def _repr_png_(self) -> bytes:
        return figure_png(self.figure())

    def write_json(self, path: str | os.PathLike, force: bool = False) -> pathlib.Path:
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n", force=force)


def sensitivity(scene: Scene, free: Sequence[str] | None = None) -> Sensitivity:
    """What each value does to the image: ∂image/∂p by one forward-mode product per component.

    **Arguments:**

    - `scene`: the `Scene`.
    - `free`: the dotted paths to differentiate by (default: every light's position, colours,
        attenuation and spot, every material's colours and shininess, the light-model ambient).

    **Returns:**

    A `Sensitivity`: the derivative images, the highlight and the rest of the objects' pixels,
    and each value's effect on both (see the module's docstring).
    """
    free = default_free(scene) if free is None else list(free)
    params, render_fn = parametrize(scene, free)
    model = render_fn.model
    image, derivatives, unspecular = map(np.asarray, _analyse(model, params))
    labels, paths, values, scales = [], [], [], []
    for parameter in model.parameters:
        value = np.ravel(np.asarray(params[parameter.path], dtype=np.float64))
        labels += _component_names(parameter.path, value.size)
        paths += [parameter.path] * value.size
        values += value.tolist()
        scales += [typical_scale(parameter, value)] * value.size
    covered = model.renderer.covered()
    specular = (image - unspecular)[..., :3].sum(-1)
    highlight = covered & (specular > 0) & (specular >= specular.max() / 2)
    return Sensitivity(
        scene.source,
        tuple(labels),
        tuple(paths),
        np.asarray(values),
        np.asarray(scales),
        image,
        derivatives[..., :3],
        highlight,
        covered & ~highlight,
    )
