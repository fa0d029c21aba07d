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


def _set_state(lights, material, ambient, projection=None, size: int = 256) -> None:
    """Lights in eye space (identity modelview), the material on both faces, an infinite
    viewer, one-sided lighting, and the `projection` (row-major; by default an orthographic box
    around the points) onto a size² viewport."""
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
    if projection is None:
        GL.glOrtho(-2.0, 2.0, -2.0, 2.0, -100.0, 100.0)
    else:
        GL.glLoadMatrixf(_fv(np.asarray(projection).T))
    GL.glViewport(0, 0, size, size)


def _bind_vertices(position, normal):
    """One interleaved vertex buffer of positions and normals, bound as GL's vertex arrays."""
    GL = _STATE["GL"]
    data = np.ascontiguousarray(np.concatenate([position, normal], axis=1), np.float32)
    buffer = GL.glGenBuffers(1)
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, buffer)
    GL.glBufferData(GL.GL_ARRAY_BUFFER, data.nbytes, data, GL.GL_STATIC_DRAW)
    GL.glEnableClientState(GL.GL_VERTEX_ARRAY)
    GL.glEnableClientState(GL.GL_NORMAL_ARRAY)
    GL.glVertexPointer(3, GL.GL_FLOAT, 24, ctypes.c_void_p(0))
    GL.glNormalPointer(GL.GL_FLOAT, 24, ctypes.c_void_p(12))
    return buffer


def _unbind(*buffers) -> None:
    GL = _STATE["GL"]
    GL.glDisableClientState(GL.GL_VERTEX_ARRAY)
    GL.glDisableClientState(GL.GL_NORMAL_ARRAY)
    GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
    GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, 0)
    GL.glDeleteBuffers(len(buffers), list(buffers))


class PointsDraw:
    """The points in one interleaved vertex buffer, drawn lit as GL_POINTS; `__call__` draws
    them once and waits with glFinish."""

    def __init__(self, position, normal, lights, material, ambient):
        _set_state(lights, material, ambient)
        self.count = len(position)
        self.buffer = _bind_vertices(position, normal)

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
        _unbind(self.buffer)


class TrianglesDraw:
    """A mesh in eye space drawn as lit, smooth-shaded GL_TRIANGLES from vertex and index
    buffers, through `projection`, with a depth test, into a size² colour buffer: the whole image,
    as GL forms it, in a context of its own with a 24-bit depth buffer. `__call__` clears, draws
    and waits with glFinish; `image()` reads it back."""

    def __init__(self, position, normal, faces, lights, material, ambient, projection, size: int):
        from OpenGL import arrays, osmesa

        GL = _STATE["GL"]
        self.size, self.frame = size, arrays.GLubyteArray.zeros((size, size, 4))
        self.context = osmesa.OSMesaCreateContextExt(osmesa.OSMESA_RGBA, 24, 0, 0, None)
        if not self.context or not osmesa.OSMesaMakeCurrent(self.context, self.frame, GL.GL_UNSIGNED_BYTE, size, size):
            raise RuntimeError("no OSMesa context with a depth buffer")
        _set_state(lights, material, ambient, projection, size)
        GL.glShadeModel(GL.GL_SMOOTH)
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glClearColor(0.0, 0.0, 0.0, 1.0)
        self.vertices = _bind_vertices(position, normal)
        indices = np.ascontiguousarray(faces, np.uint32)
        self.count = indices.size
        self.indices = GL.glGenBuffers(1)
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, self.indices)
        GL.glBufferData(GL.GL_ELEMENT_ARRAY_BUFFER, indices.nbytes, indices, GL.GL_STATIC_DRAW)

    def __call__(self) -> None:
        GL = _STATE["GL"]
        GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
        GL.glDrawElements(GL.GL_TRIANGLES, self.count, GL.GL_UNSIGNED_INT, ctypes.c_void_p(0))
        GL.glFinish()

    def image(self) -> np.ndarray:
        """The last frame, 8-bit RGBA, row 0 at the top."""
        return np.asarray(self.frame).reshape(self.size, self.size, 4)[::-1].copy()

    def close(self) -> None:
        from OpenGL import osmesa

        GL = _STATE["GL"]
        _unbind(self.vertices, self.indices)
        osmesa.OSMesaMakeCurrent(_STATE["context"], _STATE["buffer"], GL.GL_UNSIGNED_BYTE, 256, 256)
        osmesa.OSMesaDestroyContext(self.context)
