"""The camera: gluLookAt and gluPerspective, and one ray per pixel centre."""

import dataclasses

import numpy as np
from jaxtyping import Float


@dataclasses.dataclass(frozen=True)
class Camera:
    """gluLookAt(eye, center, up) then gluPerspective(fovy, aspect, near, far) on a width×height
    viewport; `aspect` is width / height unless given. Pixels no object covers get `clear_color`.
    `exposure` is the camera's gain on the image's RGB, every pixel's (the clear colour's too):
    images from elsewhere differ from GL's by one."""

    eye: Float[np.ndarray, "3"]
    center: Float[np.ndarray, "3"]
    up: Float[np.ndarray, "3"]
    fovy: float
    near: float
    far: float
    width: int
    height: int
    aspect: float
    clear_color: Float[np.ndarray, "4"]
    exposure: float = 1.0

    def view_matrix(self) -> Float[np.ndarray, "4 4"]:
        """gluLookAt: f = (center − eye)^, s = (f × up)^, u = s × f;
        M = [s; u; −f] · translate(−eye)."""
        f = _unit(self.center - self.eye)
        s = _unit(np.cross(f, self.up))
        u = np.cross(s, f)
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = s, u, -f
        m[:3, 3] = -m[:3, :3] @ self.eye
        return m

    def projection_matrix(self) -> Float[np.ndarray, "4 4"]:
        """gluPerspective: f = cot(fovy/2),
        [[f/aspect, 0, 0, 0], [0, f, 0, 0], [0, 0, (F+N)/(N−F), 2FN/(N−F)], [0, 0, −1, 0]]."""
        f = 1.0 / np.tan(np.radians(self.fovy) / 2.0)
        n, far = self.near, self.far
        return np.array(
            [
                [f / self.aspect, 0.0, 0.0, 0.0],
                [0.0, f, 0.0, 0.0],
                [0.0, 0.0, (far + n) / (n - far), 2.0 * far * n / (n - far)],
                [0.0, 0.0, -1.0, 0.0],
            ]
        )

    def ray_directions(self, rows: slice = slice(None), columns: slice = slice(None)) -> Float[np.ndarray, "H W 3"]:
        """Eye-space directions through the pixel centres (of `rows` and `columns` only, if
        given), scaled to z = −1; row 0 at the top.

        Pixel (row i, column j) has its centre at NDC x = 2(j + ½)/W − 1, y = 1 − 2(i + ½)/H,
        which the inverse projection takes to (x·aspect·tan(fovy/2), y·tan(fovy/2), −1).
        """
        t = np.tan(np.radians(self.fovy) / 2.0)
        x = (2.0 * (np.arange(self.width)[columns] + 0.5) / self.width - 1.0) * self.aspect * t
        y = (1.0 - 2.0 * (np.arange(self.height)[rows] + 0.5) / self.height) * t
        xx, yy = np.meshgrid(x, y)
        return np.stack([xx, yy, -np.ones_like(xx)], axis=-1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)
