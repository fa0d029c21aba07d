"""Random scene dicts for the Mesa conformance tests, and a float64 look at where each vertex
sits relative to the lighting equation's kinks (so that comparisons skip vertices where a
float32 rounding could flip a comparison: n·L ≈ 0, s ≈ cos(cutoff), |n| > 1 unnormalised)."""

from __future__ import annotations

import numpy as np

# -- small helpers -----------------------------------------------------------------------------


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def _affine(rng, *, scale=(1.0, 1.0, 1.0), translate=(0.0, 0.0, 0.0), rotate=True) -> list:
    m = np.eye(4)
    r = _rotation(rng) if rotate else np.eye(3)
    m[:3, :3] = r @ np.diag(scale)
    m[:3, 3] = translate
    return m.tolist()


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _colour(rng, low=0.0, high=1.0, alpha=1.0) -> list:
    return [float(x) for x in rng.uniform(low, high, 3)] + [float(alpha)]


def _light(rng, index: int, kind: str, *, frame=None, carried=None, directional_spot=False) -> dict:
    light: dict = {"index": int(index), "frame": frame or str(rng.choice(["eye", "world"]))}
    if kind == "directional":
        light["position"] = [*(_unit(rng.normal(size=3)) * rng.uniform(0.5, 2.0)).tolist(), 0.0]
        if rng.random() < 0.4:  # GL does not attenuate a directional light
            light["constant_attenuation"] = float(rng.uniform(0.2, 2.0))
            light["linear_attenuation"] = float(rng.uniform(0.0, 1.0))
            light["quadratic_attenuation"] = float(rng.uniform(0.0, 0.2))
        if directional_spot:  # GL (and Mesa) spotlight it, with L the light's direction
            light["spot_direction"] = (-np.asarray(light["position"][:3]) + rng.normal(scale=0.4, size=3)).tolist()
            light["spot_cutoff"] = float(rng.uniform(20.0, 70.0))
            light["spot_exponent"] = float(rng.uniform(0.0, 20.0))
    else:
        w = float(rng.choice([1.0, 1.0, 0.5, 2.0]))
        xyz = _unit(rng.normal(size=3)) * rng.uniform(2.5, 7.0)
        light["position"] = [*(xyz * w).tolist(), w]
        light["constant_attenuation"] = float(rng.choice([1.0, rng.uniform(0.2, 1.5), 0.0]))
        light["linear_attenuation"] = float(rng.uniform(0.0, 0.25))
        light["quadratic_attenuation"] = float(rng.uniform(0.0, 0.05))
        if light["constant_attenuation"] == 0.0:
            light["linear_attenuation"] = float(rng.uniform(0.1, 0.4))
        if kind == "spot":
            # aim roughly at the origin of the light's frame, where the objects are
            light["spot_direction"] = (-xyz + rng.normal(scale=1.0, size=3)).tolist()
            light["spot_cutoff"] = float(rng.choice([90.0, rng.uniform(10.0, 89.0), rng.uniform(20.0, 50.0)]))
            light["spot_exponent"] = float(rng.choice([0.0, 128.0, rng.uniform(0.0, 30.0)]))
    if rng.random() < 0.8:
        light["diffuse"] = _colour(rng, 0.0, 1.3)
    if rng.random() < 0.7:
        light["specular"] = _colour(rng, 0.0, 1.3)
    if rng.random() < 0.6:
        light["ambient"] = _colour(rng, 0.0, 0.5)
    if rng.random() < 0.1:  # GL never clamps colours on input: a negative ambient subtracts
        light["ambient"] = [-0.2, 0.1, -0.05, 1.0]
    if carried is not None:
        light["model_matrix"] = carried
    elif rng.random() < 0.35:
        scale = rng.uniform(0.6, 1.6, 3) if rng.random() < 0.5 else np.ones(3)
        light["model_matrix"] = _affine(rng, scale=scale, translate=rng.normal(scale=0.5, size=3))
    return light


def _material(rng) -> dict:
    m: dict = {}
    if rng.random() < 0.3:
        m["ambient_and_diffuse"] = _colour(rng, 0.0, 1.0, alpha=rng.uniform(0.2, 1.0))
    else:
        m["ambient"] = _colour(rng, 0.0, 0.8)
        m["diffuse"] = _colour(rng, 0.0, 1.2, alpha=rng.choice([1.0, rng.uniform(0.0, 1.0)]))
    m["specular"] = _colour(rng, 0.0, 1.2)
    if rng.random() < 0.4:
        m["emission"] = _colour(rng, 0.0, 0.4)
    m["shininess"] = float(rng.choice([0.0, 128.0, rng.uniform(1.0, 100.0), rng.uniform(1.0, 20.0)]))
    return m


def _inline_mesh(rng, n: int, *, max_normal=1.0) -> dict:
    """A cloud of vertices with unnormalised normals, and random faces (feedback ignores them)."""
    vertices = rng.uniform(-1.2, 1.2, size=(n, 3))
    normals = np.stack([_unit(v) for v in rng.normal(size=(n, 3))]) * rng.uniform(0.3, max_normal, size=(n, 1))
    faces = rng.integers(0, n, size=(max(1, n // 3), 3))
    return {"vertices": vertices.tolist(), "normals": normals.tolist(), "faces": faces.tolist()}


def _primitive(rng, name: str) -> dict:
    if name == "sphere":
        return {"primitive": "sphere", "radius": float(rng.uniform(0.6, 1.3)), "subdivisions": int(rng.integers(1, 3))}
    if name == "torus":
        return {
            "primitive": "torus",
            "major_radius": float(rng.uniform(0.8, 1.2)),
            "minor_radius": float(rng.uniform(0.2, 0.45)),
            "major_sections": 16,
            "minor_sections": 8,
        }
    if name == "box":
        return {"primitive": "box", "extents": rng.uniform(0.8, 2.0, 3).tolist()}
    if name == "plane":
        return {"primitive": "plane", "size": rng.uniform(1.0, 3.0, 2).tolist()}
    return {"primitive": "cylinder", "strips": int(rng.integers(5, 16))}


# -- scenes ------------------------------------------------------------------------------------


def vertex_scene(seed: int, n_lights: int = 8, n_objects: int = 3) -> dict:
    """A scene for the per-vertex comparison: `n_lights` lights of mixed kinds at random GL
    indices, objects with random transforms (non-uniform scales too), normal modes, materials,
    light subsets; inline meshes with unnormalised normals and primitives."""
    rng = np.random.default_rng(seed)
    eye = _unit(rng.normal(size=3)) * rng.uniform(6.0, 10.0)
    scene: dict = {
        "camera": {
            "eye": eye.tolist(),
            "center": rng.normal(scale=0.3, size=3).tolist(),
            "up": [0.0, 1.0, 0.0] if abs(_unit(eye)[1]) < 0.9 else [1.0, 0.0, 0.0],
        },
        "light_model": {
            "ambient": _colour(rng, 0.0, 0.6) if rng.random() < 0.7 else [1.3, 0.1, 0.7, 1.0],
            "local_viewer": bool(rng.random() < 0.5),
            "two_side": bool(rng.random() < 0.6),
            "specular": "blinn",
        },
    }
    indices = rng.permutation(8)[:n_lights]
    kinds = ["directional", "point", "spot"]
    lights = []
    for j, index in enumerate(indices):
        kind = kinds[j % 3] if j < 3 else str(rng.choice(kinds))
        light = _light(rng, index, kind)
        if rng.random() < 0.1:
            light["enabled"] = False
        lights.append(light)
    scene["lights"] = lights
    defined = [int(i) for i in indices]
    objects = []
    carrier = int(rng.integers(0, n_objects)) if rng.random() < 0.4 else -1
    for k in range(n_objects):
        choice = rng.choice(["inline", "inline", "sphere", "torus", "box", "cylinder", "plane"])
        mesh = _inline_mesh(rng, int(rng.integers(40, 80))) if choice == "inline" else _primitive(rng, str(choice))
        if choice == "inline" and rng.random() < 0.3:
            mesh = _inline_mesh(rng, int(rng.integers(40, 80)), max_normal=1.6)
        scale_kind = rng.choice(["uniform", "nonuniform", "none"])
        if scale_kind == "uniform":
            scale = [float(rng.uniform(0.6, 1.8))] * 3
        elif scale_kind == "nonuniform":
            scale = rng.uniform(0.5, 2.0, 3).tolist()
        else:
            scale = [1.0, 1.0, 1.0]
        obj: dict = {
            "name": f"obj{k}",
            "mesh": mesh,
            "model_matrix": _affine(rng, scale=scale, translate=rng.normal(scale=1.0, size=3)),
            "normalize": [False, True, "rescale"][int(rng.integers(0, 3))],
            "shade_model": str(rng.choice(["smooth", "flat"])),
            "material": _material(rng),
        }
        if rng.random() < 0.6:
            obj["lights"] = [int(i) for i in rng.permutation(defined)[: int(rng.integers(0, len(defined) + 1))]]
        if scene["light_model"]["two_side"] or rng.random() < 0.3:
            obj["back_material"] = _material(rng)
        if k == carrier:  # a lamp carried by this object (world frame, the object's transform)
            lights[-1]["frame"] = "world"
            lights[-1]["model_matrix"] = obj["model_matrix"]
        objects.append(obj)
    scene["objects"] = objects
    return scene


def two_sided_scene(size: int = 128) -> dict:
    """Back faces in view: the lecture's open cylinder seen from above (its inside shows through
    the top), and a plane turned away from the camera, with distinct back materials."""
    turn = np.radians(160.0)
    plane = np.eye(4)
    plane[:3, :3] = [[np.cos(turn), 0.0, np.sin(turn)], [0.0, 1.0, 0.0], [-np.sin(turn), 0.0, np.cos(turn)]]
    plane[:3, 3] = [2.4, -0.3, -0.5]
    back = {"ambient_and_diffuse": [0.2, 0.5, 0.9, 1.0], "specular": [0.8, 0.8, 0.8, 1.0], "shininess": 30.0}
    return {
        "camera": {
            "eye": [0.0, 5.5, 5.5],
            "center": [0.6, 0.0, 0.0],
            "up": [0.0, 1.0, 0.0],
            "fovy": 40.0,
            "width": size,
            "height": size,
            "clear_color": [0.3, 0.3, 0.3, 1.0],
        },
        "light_model": {"ambient": [0.3, 0.3, 0.3, 1.0], "two_side": True, "local_viewer": True},
        "lights": [
            {"index": 0, "frame": "eye", "position": [3.0, 6.0, 4.0, 1.0], "specular": [1.0, 1.0, 1.0, 1.0]},
            {
                "index": 1,
                "frame": "world",
                "position": [-1.0, 1.0, -0.5, 0.0],
                "diffuse": [0.5, 0.4, 0.3, 1.0],
                "specular": [0.3, 0.3, 0.3, 1.0],
            },
        ],
        "objects": [
            {
                "name": "cylinder",
                "mesh": {"primitive": "cylinder", "strips": 24},
                "material": {
                    "ambient_and_diffuse": [0.8, 0.3, 0.2, 1.0],
                    "specular": [1.0, 1.0, 1.0, 1.0],
                    "shininess": 10.0,
                },
                "back_material": back,
            },
            {
                "name": "plane",
                "mesh": {"primitive": "plane", "size": [2.0, 2.5]},
                "model_matrix": plane.tolist(),
                "material": {"ambient_and_diffuse": [0.9, 0.9, 0.2, 1.0]},
                "back_material": back,
            },
        ],
    }


def image_scene(seed: int, size: int = 96) -> dict:
    """A scene for image comparison: spheres, tori, boxes and a cylinder under several lights,
    normals kept comparable (GL_NORMALIZE, or rescale / none under rotations and uniform scales)."""
    rng = np.random.default_rng(seed)
    eye = np.array([rng.uniform(-3, 3), rng.uniform(1.0, 4.0), rng.uniform(7.0, 9.0)])
    scene: dict = {
        "camera": {
            "eye": eye.tolist(),
            "center": [0.0, 0.0, 0.0],
            "up": [0.0, 1.0, 0.0],
            "fovy": 40.0,
            "near": 1.0,
            "far": 30.0,
            "width": size,
            "height": size,
            "clear_color": [0.1, 0.2, 0.3, 1.0],
        },
        "light_model": {
            "ambient": _colour(rng, 0.0, 0.4),
            "local_viewer": bool(rng.random() < 0.5),
            "two_side": True,
            "specular": "blinn",
        },
    }
    indices = rng.permutation(8)[:5]
    scene["lights"] = [
        _light(rng, index, kind)
        for index, kind in zip(indices, ["directional", "point", "spot", "point", "directional"])
    ]
    placements = [(-1.6, 0.0, 0.0), (1.6, 0.0, 0.0), (0.0, 1.4, -1.5), (0.0, -1.3, 0.5)]
    objects = []
    for k, (name, where) in enumerate(zip(["sphere", "torus", "box", "cylinder"], placements)):
        normalize = [True, "rescale", False][k % 3]
        scale = rng.uniform(0.5, 1.5, 3).tolist() if normalize is True else [float(rng.uniform(0.7, 1.0))] * 3
        if normalize is False:
            scale = [1.0, 1.0, 1.0]
        objects.append(
            {
                "name": name,
                "mesh": _primitive(rng, name),
                "model_matrix": _affine(rng, scale=scale, translate=where),
                "normalize": normalize,
                "shade_model": "flat" if k == 2 else "smooth",
                "material": _material(rng),
                "back_material": _material(rng),
            }
        )
    scene["objects"] = objects
    return scene


# -- where the equation has kinks ------------------------------------------------------------


def _eye_light(scene, light):
    m = light.model_matrix
    if light.frame == "world":
        m = scene.camera.view_matrix() @ m
    return m @ light.homogeneous, m[:3, :3] @ light.spot_direction


def lit_normals(scene, obj) -> tuple[np.ndarray, np.ndarray]:
    """Eye-space vertices and the normals GL lights with, in float64 (independent of phongfit)."""
    mv = scene.camera.view_matrix() @ obj.model_matrix
    eye = obj.mesh.vertices @ mv[:3, :3].T + mv[:3, 3]
    inverse = np.linalg.inv(mv[:3, :3])
    n = obj.mesh.normals @ inverse  # (M^-T n) as rows
    if obj.normalize == "rescale":
        n = n / np.linalg.norm(inverse[2])
    elif obj.normalize:
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
    return eye, n


def comparable_vertices(scene, obj, *, dot_margin=1e-4, spot_margin=1e-4):
    """Which vertices to compare: (front (V,) bool, back (V,) bool, reasons), leaving out the
    vertices within a margin of a kink of the equation (n·L = 0, s = cos(cutoff), n·h = 0 for
    shininess < 1, where the lobe max(n·h, 0)^s is steep, or a step at s = 0), and those with
    |n| > 1 unless GL_NORMALIZE is on; `reasons` counts why."""
    eye, n = lit_normals(scene, obj)
    length = np.linalg.norm(n, axis=1)
    ok = np.ones(len(eye), bool)
    side_ok = [np.ones(len(eye), bool), np.ones(len(eye), bool)]
    why = {
        "long_normal": 0,
        "n_dot_L": 0,
        "spot_edge": 0,
        "n_dot_h": 0,
    }
    if obj.normalize is not True:
        bad = length > 1.0 + 1e-6
        why["long_normal"] = int(bad.sum())
        ok &= ~bad
    by_index = {light.index: light for light in scene.lights}
    unit_n = n / np.maximum(length, 1e-30)[:, None]
    two_side = scene.light_model.two_side
    materials = (obj.material, obj.back_material)
    powered = obj.material.shininess != 0 or (two_side and obj.back_material.shininess != 0)
    for i in obj.lights:
        light = by_index[i]
        p, s = _eye_light(scene, light)
        if p[3] == 0:
            L = np.broadcast_to(p[:3] / np.linalg.norm(p[:3]), eye.shape)
        else:
            to = p[:3] / p[3] - eye
            L = to / np.linalg.norm(to, axis=1, keepdims=True)
            if light.spot_cutoff != 180.0:
                spot = (-L) @ (s / np.linalg.norm(s))
                cut = max(np.cos(np.radians(light.spot_cutoff)), 0.0)
                bad = np.abs(spot - cut) < spot_margin
                why["spot_edge"] += int((bad & ok).sum())
                ok &= ~bad
        nl = np.einsum("ij,ij->i", unit_n, L)
        bad = np.abs(nl) < dot_margin
        why["n_dot_L"] += int((bad & ok).sum())
        ok &= ~bad
        if scene.light_model.local_viewer:
            viewer = -eye / np.linalg.norm(eye, axis=1, keepdims=True)
        else:
            viewer = np.array([0.0, 0.0, 1.0])
        h = L + viewer
        h = h / np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-30)
        nh = np.einsum("ij,ij->i", unit_n, h)
        for side, material in enumerate(materials):
            if side == 1 and not two_side:
                continue
            if 0.0 < material.shininess < 1.0 or (material.shininess == 0 and powered):
                bad = np.abs(nh) < 1e-3
                why["n_dot_h"] += int((bad & ok & side_ok[side]).sum())
                side_ok[side] &= ~bad
    front, back = ok & side_ok[0], ok & side_ok[1]
    if not two_side:
        back = front.copy()
    return front, back, why
