"""Bounded reparameterisations: each free value is `decode(z)` of an unconstrained, well-scaled
unknown z, so that every value a solver can reach is one GL accepts (not clipping, which would
hide the boundary from the solver's derivatives)."""

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

_CORNER = 0.01


class AbstractTransform(eqx.Module):
    """value = decode(z); encode is its inverse (clamped inside open bounds)."""

    @property
    @abc.abstractmethod
    def size(self) -> int:
        """How many unknowns."""

    @abc.abstractmethod
    def decode(self, z: Float[Array, " n"]) -> Float[Array, "..."]: ...

    @abc.abstractmethod
    def encode(self, value) -> Float[np.ndarray, " n"]: ...

    def inverse(self, value) -> Float[np.ndarray, " n"]:
        """decode's exact inverse, where encode moves a start (a colour at 0) inside."""
        return self.encode(value)

    @property
    def value_shape(self) -> tuple[int, ...]:
        """The shape of a decoded value (traced, not run)."""
        return jax.eval_shape(self.decode, jax.ShapeDtypeStruct((self.size,), float)).shape

    bounds = None  # (low, high) of each unknown's value, for the transforms with bounds
    width = 1.0  # a value's natural unit at its bound

    def decode_holding(self, z: Float[Array, " n"], hold: Float[Array, " n"]) -> Float[Array, "..."]:
        """decode(z), except the unknowns `hold` marks: at −1 the low bound, at +1 the high,
        plus width·z. A fit holds a value at its bound with z = 0, where this is the bound
        exactly and its derivative the one-sided derivative there (what the KKT test and the
        confidence limit read)."""
        value = self.decode(z)
        if self.bounds is None:
            return value
        low, high = self.bounds
        held = jnp.where(hold < 0, low, high) + self.width * z
        return jnp.where(hold != 0, held, value.reshape(-1)).reshape(value.shape)


class Elementwise(AbstractTransform):
    """A value of `shape`, one unknown per component, in units of `scale`."""

    scale: float = eqx.field(static=True)
    shape: tuple[int, ...] = eqx.field(static=True)

    @property
    def size(self):
        return int(np.prod(self.shape))


class Scaled(Elementwise):
    """value = scale·z: unbounded (light positions), z of order one."""

    def decode(self, z):
        return (self.scale * z).reshape(self.shape)

    def encode(self, value):
        return np.ravel(np.asarray(value, dtype=np.float64)) / self.scale


class NonNegative(Elementwise):
    """value = scale·(z + √(z² + 4c²))/2 ≥ 0 with c = 0.01 (colours, attenuation): the identity
    from a few c up, so colours keep their meaning as a solver moves them, and near zero a
    hyperbola whose slope decays as c²/z², not exponentially as a softplus's does, so a long
    step below zero (BFGS's line search takes them) can still come back. A start at 0 is moved
    to scale·5e-3, where the slope is a fifth. The bound itself is reached by holding the value
    there (`decode_holding`)."""

    @property
    def bounds(self):
        return (0.0, np.inf)

    @property
    def width(self):
        return self.scale

    def decode(self, z):
        return (self.scale * (z + jnp.sqrt(z * z + 4 * _CORNER**2)) / 2).reshape(self.shape)

    def encode(self, value):
        return self.inverse(np.maximum(np.ravel(np.asarray(value, dtype=np.float64)), 5e-3 * self.scale))

    def inverse(self, value):
        v = np.ravel(np.asarray(value, dtype=np.float64)) / self.scale
        return v - _CORNER**2 / v


class Interval(AbstractTransform):
    """value = low + (high − low)·sigmoid(z), inside the open interval (shininess, exponent,
    cutoff); a start on a bound is moved 1e-4 of the width inside. `stepwise` marks a value
    the image depends on only in steps (a spot cutoff: a vertex is in the cone or not), whose
    derivative is zero wherever it exists: fits search it instead of following a gradient. The
    bounds themselves are reached by holding the value there (`decode_holding`)."""

    low: float = eqx.field(static=True)
    high: float = eqx.field(static=True)
    stepwise: bool = eqx.field(static=True, default=False)

    size = 1

    @property
    def bounds(self):
        return (self.low, self.high)

    @property
    def width(self):
        return self.high - self.low

    def decode(self, z):
        return (self.low + (self.high - self.low) * jax.nn.sigmoid(z)).reshape(())

    def encode(self, value):
        u = (np.ravel(np.asarray(value, dtype=np.float64)) - self.low) / (self.high - self.low)
        u = np.clip(u, 1e-4, 1 - 1e-4)
        return np.log(u) - np.log1p(-u)


class UnitVector(AbstractTransform):
    """A direction on the unit sphere by two tangent coordinates about an axis d0:
    value = (d0 + a·t1 + b·t2)^ (gnomonic), so no radial freedom is left for JᵀJ to be singular in.
    d0 is the signed coordinate axis nearest the start, so that nearby starts share one compiled
    solve; the chart covers the open hemisphere about d0, and a start lies within 54.7° of it."""

    basis: tuple[tuple[float, ...], ...] = eqx.field(static=True)  # d0, t1, t2

    size = 2

    @staticmethod
    def about(direction) -> "UnitVector":
        d = np.asarray(direction, dtype=np.float64)
        k = int(np.argmax(np.abs(d)))
        d0 = np.sign(d[k]) * np.eye(3)[k]
        t1 = np.eye(3)[(k + 1) % 3]
        return UnitVector(tuple(map(tuple, np.stack([d0, t1, np.cross(d0, t1)]).tolist())))

    def decode(self, z):
        d0, t1, t2 = jnp.asarray(self.basis, dtype=z.dtype)
        v = d0 + z[0] * t1 + z[1] * t2
        return v / jnp.sqrt(jnp.sum(v * v))

    def encode(self, value):
        d0, t1, t2 = np.asarray(self.basis)
        v = np.asarray(value, dtype=np.float64)
        v = v / np.dot(v, d0)
        return np.array([np.dot(v, t1), np.dot(v, t2)])
