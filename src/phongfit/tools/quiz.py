"""The lecture's quiz on the ShadedCylinder (or on a scene of the student's own), answered by
computation: inverse solves for what changes the highlight and which frame the light is in, and
the evaluator's lighting error when normals are transformed by M instead of M^-T."""

import dataclasses
import pathlib

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._explain import Explanation, candidate_groups, explain, format_explanations
from .._fit import FRAMES, QUANTUM, SOLVERS, FitOptions, with_choices
from .._geometry import eye_normals, eye_positions, normalized
from .._image import prepare
from .._least_squares import solve
from .._lighting import ShadingPoints, shade
from .._params import parametrize, parse
from .._plain import fields
from .._render import render
from .._scene import Scene, default_scene, load_scene, with_camera
from .._state import to_jax

SIZE = 64
TINT = np.array([0.3, 0.5, 1.0])


@dataclasses.dataclass(frozen=True)
class Answer:
    """One question: its text, the answer in GL calls and words, the numbers behind it, and
    whether the computed answer is the one the model predicts (`expected`, in words). A question
    the scene cannot be asked (it lacks a light, an object or a specular highlight) says so as its
    answer, with no `expected` and `ok` true. `images`: the renders the answer compares, each
    (caption, (H, W, 3) RGB in [0, 1]), phongfit's own."""

    question: str
    answer: tuple[str, ...]
    numbers: dict
    expected: str
    ok: bool
    images: tuple[tuple[str, np.ndarray], ...] = ()

    def to_dict(self) -> dict:
        """The answer as JSON data, without its images."""
        return fields(self, ["question", "answer", "numbers", "expected", "ok"])


def _name(scene: Scene) -> str:
    return "ShadedCylinder" if scene.source == default_scene().source else pathlib.Path(scene.source).stem


def _rgb(scene: Scene) -> np.ndarray:
    return np.clip(render(scene)[..., :3], 0.0, 1.0)


def _with_values(scene: Scene, values: dict) -> Scene:
    """`scene` with an explanation's fitted values."""
    model = parametrize(scene, list(values))[1].model
    return scene.with_lighting(model.with_params({p: jnp.asarray(v) for p, v in values.items()}))


def _unasked(question: str, lacks: str) -> Answer:
    return Answer(question, (f"not asked of this scene: it has {lacks}.",), {"lacks": lacks}, "", True)


def highlight_scene(scene: Scene) -> Scene:
    """The scene at SIZE² lit per pixel: under GL's per-vertex (Gouraud) lighting the 10-strip
    cylinder's highlight is a few interpolated vertices, and a lower shininess and a brighter
    specular colour change it almost alike; lit per pixel (the same equation at each pixel's
    interpolated normal) the band has a shape the two change differently."""
    scene = with_camera(scene, {"width": SIZE, "height": SIZE})
    return dataclasses.replace(scene, objects=tuple(dataclasses.replace(o, lighting="pixel") for o in scene.objects))


def highlight_groups(scene: Scene, k: int = 0) -> tuple[str, ...]:
    """The groups that can change the highlight of the scene's object `k`: the positions,
    colours and attenuation of the lights it is drawn under, its materials' colours and
    shininess. Another object's material, or a light the object is not lit by, does not
    change its pixels."""
    kinds = (" position", " colours", " attenuation", " shininess")
    lights = scene.objects[k].lights

    def lights_object(path: str) -> bool:
        target = parse(scene, path)
        return target.index == k if target.kind == "material" else target.kind == "light" and target.index in lights

    return tuple(
        g.name
        for g in candidate_groups(scene)
        if g.name.endswith(kinds) and "ambient" not in g.name and all(map(lights_object, g.paths))
    )


def highlighted_object(scene: Scene) -> int | None:
    """The object with the brightest highlight in view: the largest specular term over the
    pixels that show it, the render less the render under lights without GL_SPECULAR; None
    where no pixel has one."""
    shown = prepare(scene).shown_objects()
    dull = dataclasses.replace(
        scene, lights=tuple(dataclasses.replace(x, specular=x.specular * 0) for x in scene.lights)
    )
    specular = np.sum(_rgb(scene) - _rgb(dull), axis=-1)
    peaks = [np.max(specular[shown == k], initial=0.0) for k in range(len(scene.objects))]
    return int(np.argmax(peaks)) if max(peaks) > QUANTUM else None


def _specular_lacking(scene: Scene) -> str | None:
    """What the scene lacks for a specular highlight, or None."""
    if not scene.objects or not scene.lights:
        return "no object" if not scene.objects else "no light"
    lit = any(
        np.any(o.material.specular[:3] > 0) and any(np.any(scene.light(i).specular[:3] > 0) for i in o.lights)
        for o in scene.objects
    )
    return None if lit else "no specular highlight (no object with a non-zero GL_SPECULAR under a light with one)"


def highlight_targets(scene: Scene, k: int) -> dict[str, tuple[np.ndarray, str]]:
    """The four asked-for changes of object `k`'s highlight, rendered: each (target, what was
    done). Only that object's specular term changes: its lobe cⁿ made c^(n/1.6²), whose width at
    half maximum grows ×1.6 (broader), its GL_SPECULAR ×1.5 (brighter), tinted by `TINT` (another
    colour) or 0 (gone); every other pixel is the scene's."""
    material, at = scene.objects[k].material, f"objects.{k}.material"
    changes = {
        "broader": (
            {f"{at}.shininess": material.shininess / 1.6**2},
            f"the lobe's exponent over 1.6² (GL_SHININESS {material.shininess:.4g} -> "
            f"{material.shininess / 1.6**2:.4g}: a lobe cⁿ whose width at half maximum grows ×1.6)",
        ),
        "brighter": ({f"{at}.specular": 1.5 * material.specular[:3]}, "the highlight ×1.5 (GL_SPECULAR ×1.5)"),
        "colour": (
            {f"{at}.specular": TINT * material.specular[:3]},
            f"the highlight tinted by RGB {TINT.tolist()} (bluish; GL_SPECULAR times it)",
        ),
        "disappear": ({f"{at}.specular": np.zeros(3)}, "the highlight removed (GL_SPECULAR 0)"),
    }
    return {c: (_rgb(_with_values(scene, values)), what) for c, (values, what) in changes.items()}


def _specular(e: Explanation) -> tuple[np.ndarray, np.ndarray] | None:
    """(fitted, before) specular colour of the explanation's group, if it has one."""
    path = next((p for p in e.values if p.endswith(".specular")), None)
    return None if path is None else (np.asarray(e.values[path]), np.asarray(e.before[path]))


def _unchanged_except_specular(e: Explanation) -> bool:
    return all(
        np.max(np.abs(np.asarray(v) - np.asarray(e.before[p]))) < 0.05
        for p, v in e.values.items()
        if not p.endswith(".specular")
    )


def _check_highlight(change: str, explanations: list[Explanation]) -> bool:
    """Whether the expected answer is found: the best explanation, or, for "disappear", one
    that explains the target as well as the best (shininess at its bound of 128 kills a lobe
    whose base stays under 1 just as exactly)."""
    best = explanations[0]
    if not best.good:
        return False
    if change == "broader":
        return best.group.endswith("shininess") and float(*best.values.values()) < float(*best.before.values())
    candidates = (
        [best]
        if change != "disappear"
        else [e for e in explanations if e.good and e.cost_reduction >= best.cost_reduction - 0.005]
    )
    for e in candidates:
        specular = _specular(e)
        if specular is None or not _unchanged_except_specular(e):
            continue
        fitted, before = specular
        if change == "brighter" and np.all(fitted > 1.3 * before):
            return True
        tint = fitted / np.maximum(before, 1e-6)  # a light's specular multiplies the material's
        if change == "colour" and np.allclose(tint / tint.max(), TINT / TINT.max(), atol=0.1):
            return True
        if change == "disappear" and np.all(fitted < 0.05):
            return True
    return False


EXPECTED = {
    "broader": "a lower GL_SHININESS",
    "brighter": "a brighter GL_SPECULAR (the material's or the light's), nothing else",
    "colour": "a GL_SPECULAR of the target's tint (the material's or the light's), nothing else",
    "disappear": "a GL_SPECULAR of zero (the material's or the light's), nothing else, explaining it exactly",
}


QUESTIONS = {"broader": "broader", "brighter": "brighter", "colour": "a different colour", "disappear": "disappear"}


def _asked(scene: Scene, obj: str | None) -> dict[str, str]:
    """Q1's four questions, of the scene's object `obj` where the scene has several."""
    of = f"{obj} in {_name(scene)}" if obj is not None and len(scene.objects) > 1 else _name(scene)
    whose = "its" if obj is not None and len(scene.objects) > 1 else "the"
    return {c: f"Q1 ({c}): how would you change {of} to make {whose} highlight {q}?" for c, q in QUESTIONS.items()}


def question_highlight(scene: Scene | None = None) -> list[Answer]:
    """Q1: how to make the highlight broader, brighter, a different colour, or disappear; on a
    scene of several objects, the highlight of the one whose brightest pixel holds the most
    specular light, changed by its own material and the lights it is drawn under."""
    scene = default_scene() if scene is None else scene
    if lacks := _specular_lacking(scene):
        return [_unasked(question, lacks) for question in _asked(scene, None).values()]
    scene = highlight_scene(scene)
    k = highlighted_object(scene)
    if k is None:
        lacks = "no specular highlight in view" if prepare(scene).covered().any() else "no object in view"
        return [_unasked(question, lacks) for question in _asked(scene, None).values()]
    obj, image = scene.objects[k], _rgb(scene)
    groups = highlight_groups(scene, k)
    lights = ", ".join(f"GL_LIGHT{i}" for i in obj.lights)
    solved = (
        f"solved for the smallest change of the values that light {obj.name}: its material's and its lights' ({lights})"
    )
    answers, asked = [], _asked(scene, obj.name)
    for change, (target, what) in highlight_targets(scene, k).items():
        if change == "broader" and obj.material.shininess == 0:
            answers.append(_unasked(asked[change], f"a GL_SHININESS of 0 on {obj.name}: its lobe is flat already"))
            continue
        images = (("the scene", image), (f"the target ({what})", target))
        explanations = explain(scene, target, groups=groups)
        answers.append(
            _highlight_answer(asked[change], change, f"target: {what}; {solved}", explanations, scene, images)
        )
    return answers


def _highlight_answer(question: str, change: str, head: str, explanations: list[Explanation], scene, images) -> Answer:
    """Q1's answer to one change from its explanations, best first, with the answer's render
    after the scene's and the target's `images`."""
    best = explanations[0]
    plain = lambda values: {p: v if isinstance(v, str) else np.asarray(v).tolist() for p, v in values.items()}  # noqa: E731
    return Answer(
        question=question,
        answer=(head, *format_explanations(explanations).splitlines()),
        numbers={
            "group": best.group,
            "cost_reduction": best.cost_reduction,
            "good": best.good,
            "values": plain(best.values),
            "before": plain(best.before),
            "runners_up": {e.group: e.bic - best.bic for e in explanations[1:]},
        },
        expected=EXPECTED[change],
        ok=_check_highlight(change, explanations),
        images=(*images, (f"the answer ({best.group})", _rgb(_with_values(scene, best.values)))),
    )


TRACKBALL = ((np.array([1.0, 0.0, 0.0]), 0.0), (np.array([1.0, 0.0, 0.0]), 40.0), (np.array([1.0, 1.0, 0.0]), -50.0))


def _rotation(axis: np.ndarray, degrees: float) -> np.ndarray:
    """Rodrigues' rotation matrix."""
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    t = np.radians(degrees)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def trackball_views(scene: Scene) -> list[Scene]:
    """The scene as the program shows it after each trackball rotation R: turning the scene by R
    under a fixed camera is the camera turned by R⁻¹ about the centre (eye and up), while a light
    set under the identity modelview (the eye frame) stays with the viewer."""
    views = []
    for axis, degrees in TRACKBALL:
        inverse = _rotation(axis, degrees).T
        c = scene.camera
        views.append(
            with_camera(
                scene,
                {
                    "eye": (inverse @ (c.eye - c.center) + c.center).tolist(),
                    "up": (inverse @ c.up).tolist(),
                    "width": 48,
                    "height": 48,
                },
            )
        )
    return views


@eqx.filter_jit
def _frame_cost(models, targets, z0):
    """½Σr² over all views after the fit's Levenberg–Marquardt on the light's position from z0."""
    p = models[0].parameters[0]

    def residuals(z, _):
        value = p.transform.decode(z)
        return jnp.concatenate([(m({p.path: value})[..., :3] - t).ravel() for m, t in zip(models, targets)])

    options = FitOptions()
    return solve(residuals, SOLVERS["lm"](rtol=options.rtol, atol=options.atol), z0, max_steps=30).cost


def _fit_frame(views: list[Scene], targets, frame: str, index: int) -> float:
    """The cost GL_LIGHT`index`'s position leaves when fitted to all views with the light in
    `frame`, starting where view 0 sees the scene's light."""
    scenes = [with_choices(v, {f"lights.{index}.frame": frame}, reference=views[0].camera) for v in views]
    models = [parametrize(s, [f"lights.{index}.position"])[1].model for s in scenes]
    p = models[0].parameters[0]
    z0 = jnp.asarray(p.transform.encode(np.asarray(p.get(scenes[0].lighting))), jnp.result_type(float))
    return float(_frame_cost(models, targets, z0))


def question_frame(scene: Scene | None = None) -> Answer:
    """Q2: does the mouse rotate the light with the scene (world frame) or not (eye frame)? The
    scene's first light is asked about."""
    scene = default_scene() if scene is None else scene
    question = "Q2: does the mouse rotate the scene and the light together, or just the scene?"
    if not scene.lights or not scene.objects:
        return _unasked(question, "no light" if not scene.lights else "no object")
    light = scene.lights[0]
    views = trackball_views(scene)
    targets = [jnp.asarray(render(v)[..., :3]) for v in views]
    costs = {frame: _fit_frame(views, targets, frame, light.index) for frame in FRAMES}
    frame = min(costs, key=costs.get)
    other = "world" if frame == "eye" else "eye"
    floor = sum(t.size for t in targets) * QUANTUM**2 / 24  # ½Σr² of 8-bit rounding alone
    ratio = costs[other] / max(costs[frame], floor)
    position = ", ".join(f"{x:.4g}" for x in light.homogeneous)
    look = ", ".join(f"{x:.4g}" for x in np.concatenate([scene.camera.eye, scene.camera.center, scene.camera.up]))
    if frame == "eye":
        words = (
            "Just the scene: the light stays with the viewer (eye frame), as GL_POSITION is set in init() "
            "under the identity modelview."
        )
        change = (
            "To make the light turn with the scene, set it in display() after the trackball matrix:",
            f"    glLoadIdentity(); gluLookAt({look}); glMultMatrixf(trackball);",
            f"    glLightfv(GL_LIGHT{light.index}, GL_POSITION, {{{position}}});"
            "  // now in world frame, turned by the mouse",
        )
    else:
        words = "The scene and the light together: GL_POSITION is set after the trackball matrix (world frame)."
        change = (
            "To keep the light with the viewer, set GL_POSITION before it, under the identity modelview:",
            f"    glLoadIdentity(); glLightfv(GL_LIGHT{light.index}, GL_POSITION, {{{position}}});",
        )
    turned = "world" if light.frame == "eye" else "eye"
    frame_change = {f"lights.{light.index}.frame": turned}
    images = [
        (f"view {k + 1} as shown (the light in the {light.frame} frame)", np.asarray(t)) for k, t in enumerate(targets)
    ]
    images += [
        (f"view {k + 1} with the light in the {turned} frame", _rgb(with_choices(v, frame_change, views[0].camera)))
        for k, v in enumerate(views)
    ]
    return Answer(
        question=question,
        answer=(
            words,
            (
                f"the light's position fitted to {len(views)} trackball views in each frame: the {frame} frame "
                f"leaves cost {costs[frame]:.3g}, the {other} frame {costs[other]:.3g}, {ratio:.3g}x the cost "
                f"8-bit rounding alone would leave ({floor:.3g})"
            ),
            *change,
        ),
        numbers={"frame": frame, "costs": costs, "ratio": ratio},
        expected=f"{light.frame} frame (the scene's; the lecture's program sets the light in init(): eye)",
        ok=frame == light.frame and ratio > 100,
        images=tuple(images),
    )


NORMAL_TRANSFORMS = {
    "non-uniform scale diag(2, 0.5, 1)": (np.diag([2.0, 0.5, 1.0]), True),
    "shear x += 0.8·y": (np.array([[1.0, 0.8, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), True),
    "rotation 30° about z": (_rotation(np.array([0.0, 0.0, 1.0]), 30.0), False),
    "uniform scale 2 (GL_NORMALIZE)": (2.0 * np.eye(3), False),
}


def normal_error(scene: Scene, M: np.ndarray) -> float:
    """The largest RGB difference over the cylinder's vertices between lighting with normals
    transformed by M^-T (GL's) and by M, both renormalised (GL_NORMALIZE), M the object's
    model matrix under the scene's view."""
    obj = scene.objects[0]
    model = np.eye(4)
    model[:3, :3] = M
    mv = scene.camera.view_matrix() @ model
    positions = eye_positions(mv, obj.mesh.vertices)
    lighting = to_jax(scene.lighting)
    lights = [light.in_eye_space(jnp.asarray(scene.camera.view_matrix())) for light in lighting.lights]

    def colours(normals):
        points = ShadingPoints(jnp.asarray(positions), jnp.asarray(normals))
        return np.asarray(
            shade(lighting.light_model, lights, lighting.materials[0], lighting.back_materials[0], points)[0]
        )

    right = colours(eye_normals(mv, obj.mesh.normals, True))
    wrong = colours(normalized(obj.mesh.normals @ mv[:3, :3].T))
    return float(np.max(np.abs(right - wrong)[:, :3]))


def normal_views(scene: Scene, M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The scene's first object alone under the model matrix M at SIZE², lit per vertex with
    GL_NORMALIZE: rendered as GL transforms its normals (by M^-T), and with its normals
    transformed by M instead (the mesh's normals n given as MᵀM·n, which GL's M^-T turns into M·n
    under the view's rotation)."""
    obj = scene.objects[0]
    model = np.eye(4)
    model[:3, :3] = M
    small = with_camera(scene, {"width": SIZE, "height": SIZE})
    placed = dataclasses.replace(obj, model_matrix=model, normalize=True)
    wrong = dataclasses.replace(placed, mesh=dataclasses.replace(obj.mesh, normals=obj.mesh.normals @ M.T @ M))
    return tuple(_rgb(dataclasses.replace(small, objects=(o,))) for o in (placed, wrong))


def question_normals(scene: Scene | None = None) -> Answer:
    """Q3: which transformations make normals need adjusting (M^-T instead of M)."""
    scene = default_scene() if scene is None else scene
    question = "Q3: describe two transformations after which the surface normals need adjustment."
    if not scene.lights or not scene.objects:
        return _unasked(question, "no light" if not scene.lights else "no object")
    errors = {name: normal_error(scene, M) for name, (M, _) in NORMAL_TRANSFORMS.items()}
    lines = [
        f"{name:<36} lighting error with M instead of M^-T: {error:.4f} ({255 * error:.1f} 8-bit steps)"
        for name, error in errors.items()
    ]
    ok = all(
        (errors[name] > 20 / 255) if large else (errors[name] < 1e-5) for name, (_, large) in NORMAL_TRANSFORMS.items()
    )
    return Answer(
        question=question,
        answer=(
            (
                "A non-uniform scale and a shear: normals must be transformed by M^-T (the inverse transpose), "
                "not M, or they stop being perpendicular to the surface; rotations and uniform scales keep "
                "them perpendicular, and GL_NORMALIZE (or GL_RESCALE_NORMAL) restores a uniform scale's length."
            ),
            *lines,
        ),
        numbers={"errors": errors},
        images=tuple(
            (f"{name}: normals by {by}", image)
            for name, (M, _) in NORMAL_TRANSFORMS.items()
            for by, image in zip(("M^-T (GL's)", "M"), normal_views(scene, M))
        ),
        expected="large (> 20 8-bit steps) for the non-uniform scale and the shear, zero for the rotation and the "
        "uniform scale with GL_NORMALIZE",
        ok=ok,
    )


def quiz(scene: Scene | str | pathlib.Path | None = None) -> list[Answer]:
    """Every question's answer, in order, asked of `scene` (a `Scene` or a scene file; default:
    the lecture's ShadedCylinder)."""
    scene = scene if scene is None or isinstance(scene, Scene) else load_scene(scene)
    return [*question_highlight(scene), question_frame(scene), question_normals(scene)]


def format_answers(answers: list[Answer]) -> str:
    blocks = []
    for a in answers:
        blocks.append(
            "\n".join(
                [
                    a.question,
                    *(f"  {line}" for line in a.answer),
                    *([f"  expected: {a.expected}: {'yes' if a.ok else 'NO'}"] if a.expected else []),
                ]
            )
        )
    return "\n\n".join(blocks)
