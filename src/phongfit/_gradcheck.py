"""A gradient checker, as Ceres' GradientChecker: autodiff derivatives of the image against
central finite differences, per component of each free value, in float64."""

import dataclasses
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._errors import ArgumentError
from ._params import ImageModel, parametrize, resolve
from ._plain import fields
from ._scene import Scene, load_scene

DEFAULT_STEP = float(np.finfo(np.float64).eps ** (1 / 3))  # balances h² truncation and ε/h rounding


@dataclasses.dataclass(frozen=True)
class GradientCheck:
    """One scalar component of a free value: the derivative of the projected image by forward-mode
    autodiff (`analytic`) and by central differences (`numeric`), and
    `relative_error` = |analytic − numeric| / max(|analytic|, |numeric|, noise), noise being the
    finite difference's own rounding error, so that a derivative of zero is not compared with it;
    `flagged` when that exceeds the tolerance."""

    path: str
    component: int
    analytic: float
    numeric: float
    relative_error: float
    flagged: bool

    def to_dict(self) -> dict:
        """The check as JSON data."""
        return fields(self, None)


def _float64():
    """A context in which JAX computes in float64, whatever the process's default."""
    if hasattr(jax, "enable_x64"):
        return jax.enable_x64(True)
    from jax.experimental import enable_x64  # JAX before 0.6

    return enable_x64()


def finite_difference_steps(scene: Scene, free: Sequence[str], params, step: float = DEFAULT_STEP) -> np.ndarray:
    """h = step·max(|x|, scale) per component, flattened in `free` order: the value's own size,
    or its parameter's natural scale (a position's distance, an attenuation's d^-k, 1 for
    colours and angles) where the value is near zero."""
    steps = []
    for path in free:
        scale = getattr(resolve(scene, path).transform, "scale", 1.0)
        steps.append(step * np.maximum(np.abs(np.ravel(np.asarray(params[path], np.float64))), scale))
    return np.concatenate(steps)


def _projection(model: ImageModel, weights, x):
    """⟨w, image⟩ as a function of the free values flattened in the model's order."""
    values, offset = {}, 0
    for parameter in model.parameters:
        shape = jnp.shape(parameter.get(model.lighting))
        size = int(np.prod(shape))
        values[parameter.path] = x[offset : offset + size].reshape(shape)
        offset += size
    return jnp.sum(weights * model(values))


# compiled once per scene structure, re-used by checks of scenes that share it
_project = eqx.filter_jit(_projection)
_derivative = eqx.filter_jit(
    lambda model, weights, x, t: jax.jvp(lambda x: _projection(model, weights, x), (x,), (t,))[1]
)


def check_gradients(
    scene: Scene | str, free: Sequence[str], *, step: float | None = None, tolerance: float = 1e-6, seed: int = 0
) -> list[GradientCheck]:
    """Compare, for every scalar component x_i of the `free` values (in the scene file's units),
    d⟨w, image⟩/dx_i by forward-mode autodiff through `parametrize`'s `render_fn` with
    (f(x + h e_i) − f(x − h e_i)) / 2h, w a fixed standard-normal weight per pixel channel.

    Runs in float64 (under `jax.enable_x64`, whatever the default), so that differences of
    relative size 1e-10 can be seen. A vertex on a kink of GL's equation (n·L = 0, the spot cone's
    edge) within a step of the value gets its component flagged too: there the image has no
    derivative.

    **Arguments:**

    - `scene`: a `Scene` or a scene file.
    - `free`: the dotted paths of the values to check.
    - `step`: the central difference's step, relative to each value's scale (default
        `DEFAULT_STEP`, eps^(1/3)).
    - `tolerance`: the largest relative error not flagged.
    - `seed`: the seed of the projection's weights.

    **Returns:**

    One `GradientCheck` per scalar component of the free values.
    """
    if not free:
        raise ArgumentError("free", "", "name at least one value to check, e.g. --free lights.0.position")
    if step is not None and not step > 0:
        raise ArgumentError("step", "", f"must be > 0; got {step}")
    if not tolerance >= 0:
        raise ArgumentError("tolerance", "", f"must be >= 0; got {tolerance}")
    scene = scene if isinstance(scene, Scene) else load_scene(scene)
    with _float64():
        params, render_fn = parametrize(scene, free)
        model = render_fn.model
        x0 = jnp.concatenate([jnp.ravel(params[path]) for path in free])
        h = finite_difference_steps(scene, free, params, DEFAULT_STEP if step is None else step)
        weights = np.random.default_rng(seed).standard_normal((*model.renderer.shape, 4))
        rounding = float(np.finfo(np.float64).eps * np.sum(np.abs(weights)))  # pixels are in [0, 1]
        weights = jnp.asarray(weights)
        checks, index = [], 0
        for path in free:
            for component in range(np.size(params[path])):
                e = jnp.zeros_like(x0).at[index].set(1.0)
                analytic = float(_derivative(model, weights, x0, e))
                up, down = _project(model, weights, x0 + h[index] * e), _project(model, weights, x0 - h[index] * e)
                numeric = float((up - down) / (2 * h[index]))
                noise = 1e2 * rounding / h[index]
                error = abs(analytic - numeric) / max(abs(analytic), abs(numeric), noise)
                checks.append(GradientCheck(path, component, analytic, numeric, error, bool(error > tolerance)))
                index += 1
    return checks
