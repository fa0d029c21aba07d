"""Geometry in eye space: what stays fixed while lighting is fitted."""

import numpy as np
from jaxtyping import Float

from ._meshes import Mesh


def modelview(view: Float[np.ndarray, "4 4"], model: Float[np.ndarray, "4 4"]) -> Float[np.ndarray, "4 4"]:
    return view @ model


def eye_positions(mv: Float[np.ndarray, "4 4"], vertices: Float[np.ndarray, "V 3"]) -> Float[np.ndarray, "V 3"]:
    """V = (M·v).xyz with v = (x, y, z, 1): GL lights before any divide by w."""
    return vertices @ mv[:3, :3].T + mv[:3, 3]


def eye_normals(
    mv: Float[np.ndarray, "4 4"], normals: Float[np.ndarray, "V 3"], normalize: bool | str
) -> Float[np.ndarray, "V 3"]:
    """n' = M^-T·n, then GL_NORMALIZE (n'·rsqrt(n'·n')) or GL_RESCALE_NORMAL (f·n' with
    f = 1/|third row of M⁻¹|), or neither: GL lights unnormalised normals as they are."""
    inverse = np.linalg.inv(mv[:3, :3])
    transformed = normals @ inverse
    if normalize == "rescale":
        return transformed / np.linalg.norm(inverse[2])
    if normalize:
        return normalized(transformed)
    return transformed


def normalized(v: Float[np.ndarray, "N 3"]) -> Float[np.ndarray, "N 3"]:
    """v/|v| row by row; zero rows stay zero."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, norm, out=np.zeros_like(v), where=norm > 0)


def mesh_in_eye_space(
    view: Float[np.ndarray, "4 4"], model: Float[np.ndarray, "4 4"], mesh: Mesh, normalize: bool | str
) -> tuple[Float[np.ndarray, "V 3"], Float[np.ndarray, "V 3"]]:
    mv = modelview(view, model)
    return eye_positions(mv, mesh.vertices), eye_normals(mv, mesh.normals, normalize)
