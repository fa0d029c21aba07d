"""'Show me the code': the lecture's C, init() and display(), that sets GL to a scene's state."""

import numpy as np

from ..._explain import gl_numbers
from ..._scene import Scene, keys
from ..._state import Light


def _fv(values) -> str:
    """A C99 compound literal, (GLfloat[]){...}, of the values."""
    return f"(GLfloat[]){gl_numbers(values)}" if np.size(values) > 1 else f"{float(values):.4g}"


def _bool(value: bool) -> str:
    return "GL_TRUE" if value else "GL_FALSE"


def _matrix(m: np.ndarray) -> str:
    """glMultMatrixf's column-major array of a row-major 4x4 matrix."""
    return _fv(np.asarray(m).T.ravel())


def _placement(light: Light) -> list[str]:
    """GL_POSITION and GL_SPOT_DIRECTION, set under the modelview current where this is called
    (a lamp's own model matrix pushed onto it)."""
    lines = [f"glLightfv(GL_LIGHT{light.index}, GL_POSITION, {_fv(light.homogeneous)})"]
    if light.spot:
        lines.append(f"glLightfv(GL_LIGHT{light.index}, GL_SPOT_DIRECTION, {_fv(light.spot_direction)})")
    if np.array_equal(light.model_matrix, np.eye(4)):
        return lines
    return ["glPushMatrix()", f"glMultMatrixf({_matrix(light.model_matrix)})", *lines, "glPopMatrix()"]


def gl_program(scene: Scene, rotation: np.ndarray) -> str:
    """init() and display() in the lecture's C for `scene` turned by the trackball's `rotation`
    (applied after gluLookAt, as CTrackball does)."""
    init, display = _init(scene), _display(scene, rotation)
    return "\n".join(["void init(void)", "{", *_body(init), "}", "", "void display(void)", "{", *_body(display), "}"])


def _init(scene: Scene) -> list[str]:
    """init()'s statements: the projection, the light model, each light's values, and the
    eye-frame lights' placement under the identity modelview."""
    c, model = scene.camera, scene.light_model
    init = [
        f"glClearColor({', '.join(f'{v:.4g}' for v in c.clear_color)})",
        "glMatrixMode(GL_PROJECTION)",
        "glLoadIdentity()",
        f"gluPerspective({c.fovy:.4g}, {c.aspect:.4g}, {c.near:.4g}, {c.far:.4g})",
        "glEnable(GL_DEPTH_TEST)",
        "glEnable(GL_LIGHTING)",
        f"glLightModelfv(GL_LIGHT_MODEL_AMBIENT, {_fv(model.ambient)})",
        f"glLightModeli(GL_LIGHT_MODEL_LOCAL_VIEWER, {_bool(model.local_viewer)})",
        f"glLightModeli(GL_LIGHT_MODEL_TWO_SIDE, {_bool(model.two_side)})",
    ]
    if model.specular == "phong":
        init.append("// specular: the lecture's mirror vector (Phong), which fixed-function GL has no setting for")
    for light in scene.lights:
        n = f"GL_LIGHT{light.index}"
        init += [f"glLightfv({n}, {keys.GL_LIGHT[k]}, {_fv(getattr(light, k))})" for k in keys.LIGHT_COLOURS]
        init += [f"glLightf({n}, {keys.GL_LIGHT[k]}, {_fv(getattr(light, k))})" for k in keys.ATTENUATIONS]
        init += [
            f"glLightf({n}, {keys.GL_LIGHT[k]}, {_fv(getattr(light, k))})" for k in ("spot_cutoff", "spot_exponent")
        ]
        init.append(f"{'glEnable' if light.enabled else 'glDisable'}({n})")
    eye = [light for light in scene.lights if light.frame == "eye"]
    if eye:
        init += ["glMatrixMode(GL_MODELVIEW)", "glLoadIdentity()", "// eye-frame lights: they move with the viewer"]
        init += [line for light in eye for line in _placement(light)]
    return init


def _display(scene: Scene, rotation: np.ndarray) -> list[str]:
    """display()'s statements: the camera and the trackball's rotation, the world-frame lights'
    placement, then each object drawn."""
    c = scene.camera
    display = [
        "glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT)",
        "glMatrixMode(GL_MODELVIEW)",
        "glLoadIdentity()",
        f"gluLookAt({', '.join(f'{v:.4g}' for v in (*c.eye, *c.center, *c.up))})",
    ]
    if not np.allclose(rotation, np.eye(4)):
        display.append(f"glMultMatrixf({_matrix(rotation)})  // the trackball's rotation")
    world = [light for light in scene.lights if light.frame == "world"]
    if world:
        display.append("// world-frame lights: they turn with the scene")
        display += [line for light in world for line in _placement(light)]
    enabled = {light.index for light in scene.lights if light.enabled}
    for o in scene.objects:
        display += _object(o, enabled)
    display.append("glutSwapBuffers()")
    return display


def _object(o, enabled: set[int]) -> list[str]:
    """One object's statements in display(): its model matrix, lights, shading, materials and
    colour material, and its draw."""
    lines = [f"// {o.name}", "glPushMatrix()"]
    if not np.array_equal(o.model_matrix, np.eye(4)):
        lines.append(f"glMultMatrixf({_matrix(o.model_matrix)})")
    for index in sorted(enabled ^ set(o.lights)):
        lines.append(f"{'glEnable' if index in o.lights else 'glDisable'}(GL_LIGHT{index})")
    lines.append(f"glShadeModel({'GL_FLAT' if o.shade_model == 'flat' else 'GL_SMOOTH'})")
    if o.normalize:
        lines.append(f"glEnable({'GL_RESCALE_NORMAL' if o.normalize == 'rescale' else 'GL_NORMALIZE'})")
    if o.lighting == "pixel":
        lines.append("// lit per pixel: the same equation at each fragment, a shader's work, not fixed-function GL")
    lines += _material("GL_FRONT_AND_BACK", o.material)
    if o.back_keys:
        lines += _material("GL_BACK", o.back_material, o.back_keys)
    if o.color_material is not None:
        mode = keys.GL_MATERIAL[o.color_material]
        lines += [f"glColorMaterial({keys.GL_FACE[o.color_material_face]}, {mode})", "glEnable(GL_COLOR_MATERIAL)"]
        lines.append(f"// each vertex's glColor ({len(o.mesh.colors)} of them, or a glColorPointer) is its {mode}")
    source = o.mesh_source
    if isinstance(source, dict) and source.get("primitive") == "cylinder":
        lines.append(f"drawCylinder({source.get('strips', 10)})")
    else:
        lines.append(f"// draw {o.name}'s {len(o.mesh.faces)} triangles: glBegin(GL_TRIANGLES) ... glEnd()")
    if o.normalize:
        lines.append(f"glDisable({'GL_RESCALE_NORMAL' if o.normalize == 'rescale' else 'GL_NORMALIZE'})")
    if o.color_material is not None:
        lines.append("glDisable(GL_COLOR_MATERIAL)")
    lines.append("glPopMatrix()")
    return lines


def _material(side: str, material, names=keys.MATERIAL_VALUES) -> list[str]:
    return [
        f"glMaterialf({side}, GL_SHININESS, {_fv(material.shininess)})"
        if n == "shininess"
        else f"glMaterialfv({side}, {keys.GL_MATERIAL[n]}, {_fv(getattr(material, n))})"
        for n in names
    ]


def _body(lines: list[str]) -> list[str]:
    """Indented statements, each call ended by a semicolon before its comment."""
    body = []
    for line in lines:
        call, _, comment = line.partition("  //")
        body.append(f"    {line}" if line.startswith("//") else f"    {call};" + (f"  //{comment}" if comment else ""))
    return body
