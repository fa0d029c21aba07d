"""Mesa's llvmpipe through OSMesa, for `phongfit bench`: the same vertices, lit by GL's fixed
function with the same point lights and material, drawn as GL_POINTS from a vertex buffer.

Imported only by the benchmark, and only when asked: PyOpenGL (the `bench` extra) and
libOSMesa are optional, and `available()` says why they cannot be used.
"""

import ctypes
import os

import numpy as np

_STATE: dict = {}


def available() -> str | None:
    """None when OSMesa and PyOpenGL work here, else the reason they do not."""
    if "reason" not in _STATE:
        try:
            if os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa") != "osmesa":
                raise RuntimeError(f"PYOPENGL_PLATFORM is {os.environ['PYOPENGL_PLATFORM']!r}, not 'osmesa'")
            from OpenGL import GL, arrays, osmesa

            context = osmesa.OSMesaCreateContextExt(osmesa.OSMESA_RGBA, 0, 0, 0, None)
            if not context:
                raise RuntimeError("OSMesaCreateContextExt returned NULL")
            buffer = arrays.GLubyteArray.zeros((256, 256, 4))
            if not osmesa.OSMesaMakeCurrent(context, buffer, GL.GL_UNSIGNED_BYTE, 256, 256):
                raise RuntimeError("OSMesaMakeCurrent failed")
            _STATE.update(
                GL=GL, context=context, buffer=buffer, reason=None, renderer=GL.glGetString(GL.GL_RENDERER).decode()
            )
        except Exception as error:  # noqa: BLE001 (no PyOpenGL, no libOSMesa, no context: all mean skip)
            _STATE["reason"] = f"{type(error).__name__}: {error}"
    return _STATE["reason"]


def renderer() -> str:
    return _STATE.get("renderer", "")


def _fv(values) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(values, np.float32).ravel())


def _set_state(lights, material, ambient) -> None:
    """Lights in eye space (identity modelview), the material on both faces, an infinite
    viewer, one-sided lighting, and an orthographic box around the points."""
    GL = _STATE["GL"]
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadIdentity()
    GL.glLightModelfv(GL.GL_LIGHT_MODEL_AMBIENT, _fv(ambient))
    GL.glLightModeli(GL.GL_LIGHT_MODEL_LOCAL_VIEWER, GL.GL_FALSE)
    GL.glLightModeli(GL.GL_LIGHT_MODEL_TWO_SIDE, GL.GL_FALSE)
    for i in range(8):
        GL.glDisable(GL.GL_LIGHT0 + i)
    for i, light in enumerate(lights):
        gl_light = GL.GL_LIGHT0 + i
        GL.glEnable(gl_light)
        for name in ("position", "ambient", "diffuse", "specular"):
            GL.glLightfv(gl_light, getattr(GL, f"GL_{name.upper()}"), _fv(light[name]))
        for name in ("constant_attenuation", "linear_attenuation", "quadratic_attenuation"):
            GL.glLightf(gl_light, getattr(GL, f"GL_{name.upper()}"), float(light[name]))
    for name in ("ambient", "diffuse", "specular", "emission"):
        GL.glMaterialfv(GL.GL_FRONT_AND_BACK, getattr(GL, f"GL_{name.upper()}"), _fv(material[name]))
    GL.glMaterialf(GL.GL_FRONT_AND_BACK, GL.GL_SHININESS, float(material["shininess"]))
    GL.glEnable(GL.GL_LIGHTING)
    GL.glDisable(GL.GL_DEPTH_TEST)
    GL.glMatrixMode(GL.GL_PROJECTION)
    GL.glLoadIdentity()
    GL.glOrtho(-2.0, 2.0, -2.0, 2.0, -100.0, 100.0)
    GL.glViewport(0, 0, 256, 256)


class PointsDraw:
    """The points in one interleaved vertex buffer, drawn lit as GL_POINTS; `__call__` draws
    them once and waits with glFinish."""

    def __init__(self, position, normal, lights, material, ambient):
        GL = _STATE["GL"]
        _set_state(lights, material, ambient)
        self.count = len(position)
        data = np.ascontiguousarray(np.concatenate([position, normal], axis=1), np.float32)
        self.buffer = GL.glGenBuffers(1)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, self.buffer)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, data.nbytes, data, GL.GL_STATIC_DRAW)
        GL.glEnableClientState(GL.GL_VERTEX_ARRAY)
        GL.glEnableClientState(GL.GL_NORMAL_ARRAY)
        GL.glVertexPointer(3, GL.GL_FLOAT, 24, ctypes.c_void_p(0))
        GL.glNormalPointer(GL.GL_FLOAT, 24, ctypes.c_void_p(12))

    def __call__(self) -> None:
        GL = _STATE["GL"]
        GL.glClear(GL.GL_COLOR_BUFFER_BIT)
        GL.glDrawArrays(GL.GL_POINTS, 0, self.count)
        GL.glFinish()

    def colours(self, count: int) -> np.ndarray:
        """The lit RGBA of the first `count` points, read back in feedback mode."""
        GL = _STATE["GL"]
        from OpenGL.raw.GL.VERSION import GL_1_0 as raw

        floats = count * 8 + 64
        feedback = (ctypes.c_float * floats)()
        raw.glFeedbackBuffer(floats, GL.GL_3D_COLOR, feedback)
        raw.glRenderMode(GL.GL_FEEDBACK)
        GL.glDrawArrays(GL.GL_POINTS, 0, count)
        used = raw.glRenderMode(GL.GL_RENDER)
        data = np.frombuffer(feedback, np.float32, count=used).reshape(-1, 8)
        if len(data) != count or not np.all(data[:, 0] == GL.GL_POINT_TOKEN):
            raise RuntimeError(f"feedback gave {len(data)} records for {count} points")
        return data[:, 4:8].astype(np.float64)

    def close(self) -> None:
        GL = _STATE["GL"]
        GL.glDisableClientState(GL.GL_VERTEX_ARRAY)
        GL.glDisableClientState(GL.GL_NORMAL_ARRAY)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
        GL.glDeleteBuffers(1, [self.buffer])
