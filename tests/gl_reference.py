"""OpenGL 2.1 fixed-function lighting computed by Mesa (OSMesa, llvmpipe): the reference that
phongfit's evaluator and images are checked against (see docs/lighting.md, "Against Mesa").

    AVAILABLE, REASON          whether OSMesa + PyOpenGL work here (tests skip with REASON)
    gl_shade_vertices(scene)   per object (front, back) RGBA per vertex, read back in feedback mode
    gl_render(scene)           (H, W, 4) float image (uint8 / 255), row 0 at the top
    gl_render_uint8(scene)     the same as the raw uint8 image
    gl_triangle_ids(scene)     (object, face) per pixel from an id render (-1 where nothing)

The module imports cleanly without OSMesa or PyOpenGL; the functions then raise RuntimeError.
GL state is reset before every scene (all 8 lights, both materials, the light model), since GL
state otherwise leaks from one scene into the next.
"""

from __future__ import annotations

import ctypes
import os

import numpy as np

AVAILABLE = False
REASON = ""

try:
    _platform = os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    if _platform != "osmesa":
        raise RuntimeError(f"PYOPENGL_PLATFORM is {_platform!r}; the Mesa reference needs 'osmesa'")
    from OpenGL import GL, arrays, osmesa  # noqa: E402
    from OpenGL.raw.GL.VERSION import GL_1_0 as _raw  # noqa: E402

    _CONTEXT = osmesa.OSMesaCreateContextExt(osmesa.OSMESA_RGBA, 24, 0, 0, None)
    if not _CONTEXT:
        raise RuntimeError("OSMesaCreateContextExt returned NULL")
    AVAILABLE = True
except Exception as _error:  # ImportError, missing libOSMesa, a NULL context, ...
    REASON = f"OSMesa reference unavailable: {type(_error).__name__}: {_error}"

# Every buffer ever passed to OSMesaMakeCurrent, kept for the life of the process: a buffer
# freed while the context still points at it crashes the interpreter later.
_BUFFERS: dict[tuple[int, int], object] = {}
_KEEP_ALIVE: list[object] = []

_FEEDBACK_VIEWPORT = 4096  # window units across the huge glOrtho box used in feedback mode

# feedback tokens (GL 2.1 Table 5.3) and how many floats follow each one (GL_3D_COLOR, RGBA)
_VERTEX_FLOATS = 7  # x, y, z, r, g, b, a


def _require():
    if not AVAILABLE:
        raise RuntimeError(REASON)


def _make_current(width: int, height: int) -> None:
    """Make the one context current on a (width, height) colour buffer of our own."""
    _require()
    key = (int(width), int(height))
    if key not in _BUFFERS:
        buffer = arrays.GLubyteArray.zeros((key[1], key[0], 4))
        _BUFFERS[key] = buffer
        _KEEP_ALIVE.append(buffer)
    if not osmesa.OSMesaMakeCurrent(_CONTEXT, _BUFFERS[key], GL.GL_UNSIGNED_BYTE, key[0], key[1]):
        raise RuntimeError(f"OSMesaMakeCurrent failed for {key[0]}x{key[1]}")


def _gl_matrix(m: np.ndarray) -> np.ndarray:
    """A row-major numpy 4x4 as the column-major array glLoadMatrixd / glMultMatrixd read."""
    return np.ascontiguousarray(np.asarray(m, dtype=np.float64).T)


def _fv(values) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(values, dtype=np.float32).ravel())


# -- GL state from a Scene ---------------------------------------------------------------------

_LIGHT_DEFAULTS = (
    {
        GL.GL_AMBIENT: (0.0, 0.0, 0.0, 1.0),
        GL.GL_POSITION: (0.0, 0.0, 1.0, 0.0),
        GL.GL_SPOT_DIRECTION: (0.0, 0.0, -1.0),
    }
    if AVAILABLE
    else {}
)

_MATERIAL_DEFAULTS = (
    {
        GL.GL_AMBIENT: (0.2, 0.2, 0.2, 1.0),
        GL.GL_DIFFUSE: (0.8, 0.8, 0.8, 1.0),
        GL.GL_SPECULAR: (0.0, 0.0, 0.0, 1.0),
        GL.GL_EMISSION: (0.0, 0.0, 0.0, 1.0),
    }
    if AVAILABLE
    else {}
)


_GL_FACE = {"front_and_back": GL.GL_FRONT_AND_BACK, "front": GL.GL_FRONT, "back": GL.GL_BACK} if AVAILABLE else {}
_GL_MODE = (
    {
        "ambient_and_diffuse": GL.GL_AMBIENT_AND_DIFFUSE,
        "ambient": GL.GL_AMBIENT,
        "diffuse": GL.GL_DIFFUSE,
        "specular": GL.GL_SPECULAR,
        "emission": GL.GL_EMISSION,
    }
    if AVAILABLE
    else {}
)


def _reset_state() -> None:
    """Every piece of GL state the harness touches, back to Table 2.10's defaults."""
    GL.glDisable(GL.GL_COLOR_MATERIAL)
    GL.glColorMaterial(GL.GL_FRONT_AND_BACK, GL.GL_AMBIENT_AND_DIFFUSE)
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadIdentity()
    for i in range(8):
        light = GL.GL_LIGHT0 + i
        GL.glDisable(light)
        bright = (1.0, 1.0, 1.0, 1.0) if i == 0 else (0.0, 0.0, 0.0, 1.0)
        GL.glLightfv(light, GL.GL_AMBIENT, _fv(_LIGHT_DEFAULTS[GL.GL_AMBIENT]))
        GL.glLightfv(light, GL.GL_DIFFUSE, _fv(bright))
        GL.glLightfv(light, GL.GL_SPECULAR, _fv(bright))
        GL.glLightfv(light, GL.GL_POSITION, _fv(_LIGHT_DEFAULTS[GL.GL_POSITION]))
        GL.glLightfv(light, GL.GL_SPOT_DIRECTION, _fv(_LIGHT_DEFAULTS[GL.GL_SPOT_DIRECTION]))
        GL.glLightf(light, GL.GL_SPOT_EXPONENT, 0.0)
        GL.glLightf(light, GL.GL_SPOT_CUTOFF, 180.0)
        GL.glLightf(light, GL.GL_CONSTANT_ATTENUATION, 1.0)
        GL.glLightf(light, GL.GL_LINEAR_ATTENUATION, 0.0)
        GL.glLightf(light, GL.GL_QUADRATIC_ATTENUATION, 0.0)
    for face in (GL.GL_FRONT, GL.GL_BACK):
        for name, value in _MATERIAL_DEFAULTS.items():
            GL.glMaterialfv(face, name, _fv(value))
        GL.glMaterialf(face, GL.GL_SHININESS, 0.0)
    GL.glLightModelfv(GL.GL_LIGHT_MODEL_AMBIENT, _fv((0.2, 0.2, 0.2, 1.0)))
    GL.glLightModeli(GL.GL_LIGHT_MODEL_LOCAL_VIEWER, GL.GL_FALSE)
    GL.glLightModeli(GL.GL_LIGHT_MODEL_TWO_SIDE, GL.GL_FALSE)
    GL.glLightModeli(GL.GL_LIGHT_MODEL_COLOR_CONTROL, GL.GL_SINGLE_COLOR)
    for cap in (
        GL.GL_NORMALIZE,
        GL.GL_RESCALE_NORMAL,
        GL.GL_COLOR_MATERIAL,
        GL.GL_CULL_FACE,
        GL.GL_LIGHTING,
        GL.GL_DEPTH_TEST,
        GL.GL_BLEND,
        GL.GL_DITHER,
        GL.GL_FOG,
        GL.GL_TEXTURE_2D,
        GL.GL_ALPHA_TEST,
        GL.GL_SCISSOR_TEST,
        GL.GL_STENCIL_TEST,
    ):
        GL.glDisable(cap)
    GL.glFrontFace(GL.GL_CCW)
    GL.glShadeModel(GL.GL_SMOOTH)
    GL.glPolygonMode(GL.GL_FRONT_AND_BACK, GL.GL_FILL)
    GL.glColor4f(1.0, 1.0, 1.0, 1.0)


def _set_lighting(scene) -> None:
    """Light model and all the scene's lights (disabled; objects enable their own)."""
    lm = scene.light_model
    if lm.specular != "blinn":
        raise ValueError('GL has only the half-vector ("blinn") specular model')
    GL.glLightModelfv(GL.GL_LIGHT_MODEL_AMBIENT, _fv(lm.ambient))
    GL.glLightModeli(GL.GL_LIGHT_MODEL_LOCAL_VIEWER, GL.GL_TRUE if lm.local_viewer else GL.GL_FALSE)
    GL.glLightModeli(GL.GL_LIGHT_MODEL_TWO_SIDE, GL.GL_TRUE if lm.two_side else GL.GL_FALSE)
    view = scene.camera.view_matrix()
    GL.glMatrixMode(GL.GL_MODELVIEW)
    for light in scene.lights:
        gl_light = GL.GL_LIGHT0 + int(light.index)
        # the modelview current when GL_POSITION / GL_SPOT_DIRECTION are set places the light
        if light.frame == "world":
            GL.glLoadMatrixd(_gl_matrix(view))
        else:
            GL.glLoadIdentity()
        GL.glMultMatrixd(_gl_matrix(light.model_matrix))
        GL.glLightfv(gl_light, GL.GL_POSITION, _fv(light.homogeneous))
        GL.glLightfv(gl_light, GL.GL_SPOT_DIRECTION, _fv(light.spot_direction))
        GL.glLightfv(gl_light, GL.GL_AMBIENT, _fv(light.ambient))
        GL.glLightfv(gl_light, GL.GL_DIFFUSE, _fv(light.diffuse))
        GL.glLightfv(gl_light, GL.GL_SPECULAR, _fv(light.specular))
        GL.glLightf(gl_light, GL.GL_SPOT_CUTOFF, float(light.spot_cutoff))
        GL.glLightf(gl_light, GL.GL_SPOT_EXPONENT, float(light.spot_exponent))
        GL.glLightf(gl_light, GL.GL_CONSTANT_ATTENUATION, float(light.constant_attenuation))
        GL.glLightf(gl_light, GL.GL_LINEAR_ATTENUATION, float(light.linear_attenuation))
        GL.glLightf(gl_light, GL.GL_QUADRATIC_ATTENUATION, float(light.quadratic_attenuation))
    GL.glLoadIdentity()


def _set_object_state(scene, obj) -> None:
    """Enable exactly the object's lights, set both materials, the colour material and the
    normal mode."""
    GL.glDisable(GL.GL_COLOR_MATERIAL)  # before glMaterial: on, it would track the current colour
    for i in range(8):
        GL.glDisable(GL.GL_LIGHT0 + i)
    for i in obj.lights:
        GL.glEnable(GL.GL_LIGHT0 + int(i))
    for face, material in ((GL.GL_FRONT, obj.material), (GL.GL_BACK, obj.back_material)):
        GL.glMaterialfv(face, GL.GL_AMBIENT, _fv(material.ambient))
        GL.glMaterialfv(face, GL.GL_DIFFUSE, _fv(material.diffuse))
        GL.glMaterialfv(face, GL.GL_SPECULAR, _fv(material.specular))
        GL.glMaterialfv(face, GL.GL_EMISSION, _fv(material.emission))
        GL.glMaterialf(face, GL.GL_SHININESS, float(material.shininess))
    if obj.color_material is not None:
        GL.glColorMaterial(_GL_FACE[obj.color_material_face], _GL_MODE[obj.color_material])
        GL.glEnable(GL.GL_COLOR_MATERIAL)
    GL.glDisable(GL.GL_NORMALIZE)
    GL.glDisable(GL.GL_RESCALE_NORMAL)
    if obj.normalize == "rescale":
        GL.glEnable(GL.GL_RESCALE_NORMAL)
    elif obj.normalize:
        GL.glEnable(GL.GL_NORMALIZE)
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadMatrixd(_gl_matrix(scene.camera.view_matrix() @ obj.model_matrix))


# -- feedback: per-vertex colours ----------------------------------------------------------------


def _rgba(colors: np.ndarray | None) -> np.ndarray | None:
    """Vertex colours as glColorPointer(4, GL_FLOAT) reads them: RGB takes alpha 1."""
    if colors is None:
        return None
    colors = np.asarray(colors, dtype=np.float32)
    if colors.shape[1] == 3:
        colors = np.concatenate([colors, np.ones((len(colors), 1), np.float32)], axis=1)
    return np.ascontiguousarray(colors)


def _draw_arrays(mode, vertices: np.ndarray, normals: np.ndarray, colors: np.ndarray | None = None) -> None:
    """glDrawArrays of vertices and normals, and of RGBA `colors` (GL_COLOR_ARRAY) where given."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    normals = np.ascontiguousarray(normals, dtype=np.float64)
    GL.glEnableClientState(GL.GL_VERTEX_ARRAY)
    GL.glEnableClientState(GL.GL_NORMAL_ARRAY)
    GL.glVertexPointer(3, GL.GL_DOUBLE, 0, vertices)
    GL.glNormalPointer(GL.GL_DOUBLE, 0, normals)
    if colors is not None:
        colors = np.ascontiguousarray(colors, dtype=np.float32)
        GL.glEnableClientState(GL.GL_COLOR_ARRAY)
        GL.glColorPointer(4, GL.GL_FLOAT, 0, colors)
    GL.glDrawArrays(mode, 0, len(vertices))
    GL.glDisableClientState(GL.GL_VERTEX_ARRAY)
    GL.glDisableClientState(GL.GL_NORMAL_ARRAY)
    if colors is not None:
        GL.glDisableClientState(GL.GL_COLOR_ARRAY)


def _feedback(draw, capacity: int) -> list[tuple[int, np.ndarray]]:
    """Run `draw()` in GL_FEEDBACK mode (GL_3D_COLOR): a list of (token, (n, 7) vertices)."""
    buffer = (ctypes.c_float * capacity)()
    _raw.glFeedbackBuffer(capacity, GL.GL_3D_COLOR, buffer)
    _raw.glRenderMode(GL.GL_FEEDBACK)
    draw()
    count = _raw.glRenderMode(GL.GL_RENDER)
    if count < 0:
        raise RuntimeError(f"feedback buffer of {capacity} floats overflowed")
    data = np.frombuffer(buffer, dtype=np.float32, count=count).astype(np.float64)
    out, k = [], 0
    while k < count:
        token = int(data[k])
        k += 1
        if token == GL.GL_PASS_THROUGH_TOKEN:
            k += 1
            continue
        if token == GL.GL_POLYGON_TOKEN:
            n = int(data[k])
            k += 1
        elif token in (GL.GL_LINE_TOKEN, GL.GL_LINE_RESET_TOKEN):
            n = 2
        elif token in (GL.GL_POINT_TOKEN, GL.GL_BITMAP_TOKEN, GL.GL_DRAW_PIXEL_TOKEN, GL.GL_COPY_PIXEL_TOKEN):
            n = 1
        else:
            raise RuntimeError(f"unknown feedback token {token} at {k - 1}")
        out.append((token, data[k : k + n * _VERTEX_FLOATS].reshape(n, _VERTEX_FLOATS)))
        k += n * _VERTEX_FLOATS
    return out


def _eye_vertices(scene, obj) -> np.ndarray:
    mv = scene.camera.view_matrix() @ obj.model_matrix
    return obj.mesh.vertices @ mv[:3, :3].T + mv[:3, 3]


def gl_shade_vertices(scene) -> list[tuple[np.ndarray, np.ndarray]]:
    """Mesa's lit colours at every vertex of every object: (front (V, 4), back (V, 4)).

    Front colours are read from GL_POINTS in feedback mode (points always take the front
    colour). Back colours (only when TWO_SIDE is on; otherwise back = front as GL gives back
    faces the front colour) come from one triangle per vertex whose first vertex is that vertex
    with its normal, and whose other two corners are offset in eye space so that it is clockwise
    in window space with an area of ~1000 square window units. The projection is a glOrtho box
    around all eye-space vertices, so nothing is clipped; lighting does not depend on it.
    """
    _require()
    _make_current(1, 1)
    _reset_state()
    _set_lighting(scene)
    GL.glEnable(GL.GL_LIGHTING)
    GL.glShadeModel(GL.GL_SMOOTH)
    GL.glViewport(0, 0, _FEEDBACK_VIEWPORT, _FEEDBACK_VIEWPORT)
    results = []
    for obj in scene.objects:
        eye = _eye_vertices(scene, obj)
        reach = float(np.abs(eye).max()) + 1.0
        box = 4.0 * reach
        GL.glMatrixMode(GL.GL_PROJECTION)
        GL.glLoadIdentity()
        GL.glOrtho(-box, box, -box, box, -box, box)
        _set_object_state(scene, obj)
        vertices, normals, colors = obj.mesh.vertices, obj.mesh.normals, _rgba(obj.mesh.colors)

        front = _points_feedback(vertices, normals, colors)
        if scene.light_model.two_side:
            back = _back_feedback(scene, obj, vertices, normals, colors, eye, reach)
        else:
            back = front.copy()
        results.append((front, back))
    GL.glMatrixMode(GL.GL_PROJECTION)
    GL.glLoadIdentity()
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadIdentity()
    assert all(len(f) == len(o.mesh.vertices) for (f, _), o in zip(results, scene.objects))
    return results


def _points_feedback(vertices, normals, colors) -> np.ndarray:
    n = len(vertices)
    records = _feedback(lambda: _draw_arrays(GL.GL_POINTS, vertices, normals, colors), n * (1 + _VERTEX_FLOATS) + 64)
    if len(records) != n or any(t != GL.GL_POINT_TOKEN for t, _ in records):
        raise RuntimeError(f"feedback gave {len(records)} records for {n} points")
    return np.stack([v[0, 3:] for _, v in records])


def _back_feedback(scene, obj, vertices, normals, colors, eye, reach) -> np.ndarray:
    """One clockwise (in window space) triangle per vertex; its first corner is the vertex."""
    n = len(vertices)
    mv = scene.camera.view_matrix() @ obj.model_matrix
    inverse = np.linalg.inv(mv)
    d = 0.05 * reach
    # V, V + (0, d, 0), V + (d, 0, 0): clockwise seen from +z, and glOrtho keeps orientation
    corners_eye = np.stack([eye, eye + [0.0, d, 0.0], eye + [d, 0.0, 0.0]], axis=1)  # (n, 3, 3)
    corners_obj = corners_eye @ inverse[:3, :3].T + inverse[:3, 3]
    corners_obj[:, 0] = vertices  # the lit corner is exactly the mesh vertex
    tri_vertices = corners_obj.reshape(-1, 3)
    tri_normals = np.repeat(normals, 3, axis=0)
    tri_colors = None if colors is None else np.repeat(colors, 3, axis=0)
    records = _feedback(
        lambda: _draw_arrays(GL.GL_TRIANGLES, tri_vertices, tri_normals, tri_colors),
        n * (2 + 3 * _VERTEX_FLOATS) + 64,
    )
    if len(records) != n or any(t != GL.GL_POLYGON_TOKEN or len(v) != 3 for t, v in records):
        raise RuntimeError(f"feedback gave {len(records)} polygons for {n} back-facing triangles")
    window = np.stack([v[:, :2] for _, v in records])  # (n, 3, 2)
    e1, e2 = window[:, 1] - window[:, 0], window[:, 2] - window[:, 0]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    if not np.all(area < -100.0):
        raise RuntimeError(f"a back-colour triangle is not clearly clockwise (area {area.max():g})")
    # the first corner came back first, at the vertex's own window position
    expected = (eye[:, :2] / (4.0 * reach) + 1.0) * (_FEEDBACK_VIEWPORT / 2.0)
    if not np.allclose(window[:, 0], expected, atol=1e-2 * max(1.0, _FEEDBACK_VIEWPORT / 1000)):
        raise RuntimeError("feedback reordered the corners of a back-colour triangle")
    return np.stack([v[0, 3:] for _, v in records])


# -- images ----------------------------------------------------------------------------------


def _setup_camera(scene) -> None:
    camera = scene.camera
    _make_current(camera.width, camera.height)
    _reset_state()
    GL.glViewport(0, 0, camera.width, camera.height)
    GL.glMatrixMode(GL.GL_PROJECTION)
    GL.glLoadMatrixd(_gl_matrix(camera.projection_matrix()))
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadIdentity()
    GL.glEnable(GL.GL_DEPTH_TEST)
    GL.glDepthFunc(GL.GL_LESS)
    GL.glClearDepth(1.0)


def _draw_faces(obj, colors: bool = True) -> None:
    """The object's triangles as GL_TRIANGLES, each face's corners in its own order (so the
    provoking vertex, the last, is the mesh's), one glNormal per vertex, and the mesh's vertex
    colours with `colors` (else the colour array already set, if any)."""
    faces = obj.mesh.faces.reshape(-1)
    rgba = _rgba(obj.mesh.colors) if colors else None
    _draw_arrays(
        GL.GL_TRIANGLES, obj.mesh.vertices[faces], obj.mesh.normals[faces], None if rgba is None else rgba[faces]
    )


def _read_pixels(camera) -> np.ndarray:
    GL.glFinish()
    data = GL.glReadPixels(0, 0, camera.width, camera.height, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE)
    image = np.frombuffer(bytes(data), dtype=np.uint8).reshape(camera.height, camera.width, 4)
    return image[::-1].copy()  # GL's row 0 is the bottom


def gl_render_uint8(scene) -> np.ndarray:
    """Mesa's (H, W, 4) uint8 image of the scene, row 0 at the top."""
    _require()
    _setup_camera(scene)
    _set_lighting(scene)
    clear = np.asarray(scene.camera.clear_color, dtype=np.float64)
    GL.glClearColor(*map(float, clear))
    GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
    GL.glEnable(GL.GL_LIGHTING)
    for obj in scene.objects:
        _set_object_state(scene, obj)
        GL.glShadeModel(GL.GL_FLAT if obj.shade_model == "flat" else GL.GL_SMOOTH)
        _draw_faces(obj)
    image = _read_pixels(scene.camera)
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadIdentity()
    return image


def gl_render(scene) -> np.ndarray:
    """Mesa's (H, W, 4) image as floats in [0, 1] (uint8 / 255), row 0 at the top."""
    return gl_render_uint8(scene).astype(np.float64) / 255.0


def gl_triangle_ids(scene) -> tuple[np.ndarray, np.ndarray]:
    """Which (object, face) Mesa's rasteriser shows at each pixel: two (H, W) int arrays, -1
    where the clear colour shows. Drawn unlit and flat, each face in a colour encoding its
    global index + 1 in 24 bits, with the same depth test and triangles as gl_render."""
    _require()
    camera = scene.camera
    _setup_camera(scene)
    GL.glDisable(GL.GL_LIGHTING)
    GL.glShadeModel(GL.GL_FLAT)
    GL.glClearColor(0.0, 0.0, 0.0, 0.0)
    GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
    first = np.cumsum([0] + [len(o.mesh.faces) for o in scene.objects])
    if first[-1] >= 2**24 - 1:
        raise ValueError("too many faces to encode in 24 bits")
    GL.glEnableClientState(GL.GL_COLOR_ARRAY)
    for k, obj in enumerate(scene.objects):
        GL.glMatrixMode(GL.GL_MODELVIEW)
        GL.glLoadMatrixd(_gl_matrix(camera.view_matrix() @ obj.model_matrix))
        ids = first[k] + np.arange(len(obj.mesh.faces)) + 1
        rgb = np.stack([ids & 255, (ids >> 8) & 255, (ids >> 16) & 255, np.full_like(ids, 255)], axis=1)
        colours = np.ascontiguousarray(np.repeat(rgb, 3, axis=0).astype(np.uint8))
        GL.glColorPointer(4, GL.GL_UNSIGNED_BYTE, 0, colours)
        _draw_faces(obj, colors=False)
    GL.glDisableClientState(GL.GL_COLOR_ARRAY)
    image = _read_pixels(camera).astype(np.int64)
    code = image[..., 0] | (image[..., 1] << 8) | (image[..., 2] << 16)
    index = code - 1
    obj_id = np.searchsorted(first, index, side="right") - 1
    obj_id = np.where(index >= 0, obj_id, -1)
    face_id = np.where(index >= 0, index - first[np.clip(obj_id, 0, None)], -1)
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadIdentity()
    return obj_id, face_id


def glu_camera_matrices(camera) -> tuple[np.ndarray, np.ndarray]:
    """GLU's own gluLookAt and gluPerspective for `camera`, as row-major (view, projection),
    read back with glGetDoublev (float32 inside Mesa). Raises RuntimeError without libGLU."""
    _require()
    try:
        from OpenGL import GLU
    except Exception as error:  # no libGLU
        raise RuntimeError(f"GLU unavailable: {error}") from None
    _make_current(1, 1)
    GL.glMatrixMode(GL.GL_MODELVIEW)
    GL.glLoadIdentity()
    GLU.gluLookAt(*map(float, camera.eye), *map(float, camera.center), *map(float, camera.up))
    view = np.array(GL.glGetDoublev(GL.GL_MODELVIEW_MATRIX), dtype=np.float64).reshape(4, 4).T
    GL.glLoadIdentity()
    GL.glMatrixMode(GL.GL_PROJECTION)
    GL.glLoadIdentity()
    GLU.gluPerspective(float(camera.fovy), float(camera.aspect), float(camera.near), float(camera.far))
    projection = np.array(GL.glGetDoublev(GL.GL_PROJECTION_MATRIX), dtype=np.float64).reshape(4, 4).T
    GL.glLoadIdentity()
    GL.glMatrixMode(GL.GL_MODELVIEW)
    return view, projection


def interior_pixels(ids: np.ndarray) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood is all the same (non-background) id."""
    h, w = ids.shape
    padded = np.pad(ids, 1, constant_values=-2)
    same = ids >= 0
    for dy in range(3):
        for dx in range(3):
            same &= padded[dy : dy + h, dx : dx + w] == ids
    return same
