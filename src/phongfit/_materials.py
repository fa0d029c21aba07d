"""Materials: the state glMaterialfv sets for one face."""

import equinox as eqx
from jaxtyping import Array, Float


class Material(eqx.Module):
    """GL_AMBIENT, GL_DIFFUSE, GL_SPECULAR, GL_EMISSION (RGBA) and GL_SHININESS of one face.

    The lit colour's alpha is the diffuse alpha (OpenGL 2.1, section 2.14.1).
    """

    ambient: Float[Array, "4"]
    diffuse: Float[Array, "4"]
    specular: Float[Array, "4"]
    emission: Float[Array, "4"]
    shininess: Float[Array, ""]
