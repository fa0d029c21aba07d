"""phongfit against Mesa (OSMesa, llvmpipe): per-vertex colours read back in feedback mode, and
8-bit images, on the lecture's ShadedCylinder and on generated scenes.

Run with -s to see the counts and maximum differences. See tests/gl_reference.py for how GL
state is set from a Scene, and tests/scene_gen.py for the generated scenes and for the vertices
left out of the comparison (kinks of the equation, long normals). Mesa's departures from GL's
text at shininess 0, which phongfit follows, are tested on their own below.
"""

import dataclasses
import os
import sys

import jax
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import gl_reference as gl  # noqa: E402
import scene_gen  # noqa: E402

import phongfit  # noqa: E402
from phongfit.internals import trace  # noqa: E402

# every test but the coverage one (which only reads the generated scenes) is marked mesa too
pytestmark = pytest.mark.skipif(not gl.AVAILABLE, reason=gl.REASON or "OSMesa unavailable")

VERTEX_TOLERANCE = 1e-3
N_VERTEX_SCENES = 30
VERTEX_SEEDS = [1000 + k for k in range(N_VERTEX_SCENES)]
IMAGE_SEEDS = [0, 1]


def _vertex_scene(seed: int) -> dict:
    k = seed - VERTEX_SEEDS[0]
    return scene_gen.vertex_scene(seed, n_lights=1 + k % 8, n_objects=2 + k % 2)


# -- per-vertex colours --------------------------------------------------------------------------


def _compare_vertices(scene, label: str) -> dict:
    """Compare shade_vertices with Mesa's feedback colours; returns counts and the worst case."""
    ours = phongfit.shade_vertices(scene)
    mesa = gl.gl_shade_vertices(scene)
    stats = {"vertices": 0, "compared": 0, "max": 0.0, "worst": None, "skipped": {}, "mesa": mesa}
    for obj, (front, back), (our_front, our_back) in zip(scene.objects, mesa, ours):
        ok_front, ok_back, why = scene_gen.comparable_vertices(scene, obj)
        for name, count in why.items():
            stats["skipped"][name] = stats["skipped"].get(name, 0) + count
        for side, m, o, ok in (("front", front, our_front, ok_front), ("back", back, our_back, ok_back)):
            diff = np.abs(m - o).max(axis=1)
            stats["vertices"] += len(diff)
            stats["compared"] += int(ok.sum())
            if ok.any():
                i = int(np.argmax(np.where(ok, diff, -1.0)))
                if diff[i] > stats["max"]:
                    stats["max"] = float(diff[i])
                    stats["worst"] = (label, obj.name, side, i, m[i].round(6).tolist(), o[i].round(6).tolist())
    return stats


def _same_material(a, b) -> bool:
    return all(
        np.array_equal(getattr(a, n), getattr(b, n))
        for n in ("ambient", "diffuse", "specular", "emission", "shininess")
    )


def _merge(total: dict, stats: dict) -> None:
    total["vertices"] += stats["vertices"]
    total["compared"] += stats["compared"]
    for name, count in stats["skipped"].items():
        total["skipped"][name] = total["skipped"].get(name, 0) + count
    if stats["max"] >= total["max"]:
        total["max"], total["worst"] = stats["max"], stats["worst"]


@pytest.mark.mesa
def test_harness_back_colours_are_the_back_side_lit_with_the_back_material():
    """The feedback harness's own facing logic, independent of phongfit: the back colour of a
    vertex equals the front colour of the same vertex with −n and the back material as front."""
    rng = np.random.default_rng(7)
    mesh = scene_gen._inline_mesh(rng, 60)
    light = {"index": 0, "position": [2.0, 3.0, 4.0, 1.0], "ambient": [0.1, 0.1, 0.1, 1.0]}
    front = {"ambient_and_diffuse": [0.8, 0.2, 0.1, 1.0], "specular": [0.5, 0.5, 0.5, 1.0], "shininess": 20.0}
    back = {
        "ambient_and_diffuse": [0.1, 0.3, 0.9, 0.5],
        "specular": [0.9, 0.9, 0.2, 1.0],
        "shininess": 5.0,
        "emission": [0.05, 0.0, 0.1, 1.0],
    }
    base = {"camera": {"eye": [1.0, 2.0, 9.0]}, "lights": [light]}
    two_sided = phongfit.load_scene(
        {
            **base,
            "light_model": {"two_side": True},
            "objects": [{"mesh": mesh, "material": front, "back_material": back}],
        }
    )
    flipped_mesh = dict(mesh, normals=(-np.asarray(mesh["normals"])).tolist())
    flipped = phongfit.load_scene(
        {**base, "light_model": {"two_side": False}, "objects": [{"mesh": flipped_mesh, "material": back}]}
    )
    one_sided = phongfit.load_scene(
        {
            **base,
            "light_model": {"two_side": False},
            "objects": [{"mesh": mesh, "material": front, "back_material": back}],
        }
    )
    ((mesa_front, mesa_back),) = gl.gl_shade_vertices(two_sided)
    ((flipped_front, _),) = gl.gl_shade_vertices(flipped)
    ((one_front, one_back),) = gl.gl_shade_vertices(one_sided)
    differ = np.abs(mesa_front - mesa_back).max(axis=1)
    print(
        f"\n[harness] {len(differ)} vertices: front/back differ by up to {differ.max():.3f} "
        f"(min {differ.min():.3f}); back vs flipped front max {np.abs(mesa_back - flipped_front).max():.2e}"
    )
    assert np.all(differ > 0.01), "two-sided back colours must differ from front colours here"
    assert np.abs(mesa_back - flipped_front).max() < 1e-6
    assert np.abs(mesa_front - one_front).max() < 1e-6
    assert np.array_equal(one_front, one_back), "without TWO_SIDE the harness reports back = front"


@pytest.mark.mesa
def test_feedback_shaded_cylinder_vertex_colours_match_mesa():
    scene = phongfit.default_scene()
    stats = _compare_vertices(scene, "ShadedCylinder")
    print(
        f"\n[ShadedCylinder vertices] compared {stats['compared']}/{stats['vertices']} "
        f"(front+back), max |diff| {stats['max']:.2e}, skipped {stats['skipped']}"
    )
    assert stats["compared"] == stats["vertices"]
    assert stats["max"] <= VERTEX_TOLERANCE, stats["worst"]


@pytest.mark.mesa
@pytest.mark.slow
def test_feedback_generated_scenes_vertex_colours_match_mesa():
    """30 seeded scenes, 1–8 lights of every kind, every scene key (see the coverage test).
    phongfit's colours are computed operation by operation (`jax.disable_jit`): each scene is a
    structure of its own, whose compiled program would serve it alone, while each operation is
    compiled once for its shapes and used again by the scenes that share them."""
    total = {"vertices": 0, "compared": 0, "max": 0.0, "worst": None, "skipped": {}}
    failures = []
    back_differs = 0
    for seed in VERTEX_SEEDS:
        scene = phongfit.load_scene(_vertex_scene(seed))
        with jax.disable_jit():
            stats = _compare_vertices(scene, f"seed {seed}")
        _merge(total, stats)
        if stats["max"] > VERTEX_TOLERANCE:
            failures.append(stats["worst"] + (stats["max"],))
        if scene.light_model.two_side:
            for obj, (front, back) in zip(scene.objects, stats["mesa"]):
                if not _same_material(obj.material, obj.back_material) and np.abs(front - back).max() > 0.01:
                    back_differs += 1
    fraction = total["compared"] / total["vertices"]
    print(
        f"\n[generated vertices] {len(VERTEX_SEEDS)} scenes: compared {total['compared']}/{total['vertices']} "
        f"front+back colours ({100 * fraction:.1f}%), max |diff| {total['max']:.2e} at {total['worst']}; "
        f"skipped {total['skipped']}; objects whose Mesa back colours differ from front: {back_differs}"
    )
    assert not failures, "phongfit differs from Mesa:\n" + "\n".join(map(str, failures))
    assert fraction > 0.6, "too many vertices left out of the comparison"
    assert back_differs >= 5


def test_generated_scenes_cover_every_scene_key():
    """The generated set exercises every key the per-vertex comparison claims to cover."""
    seen = set()
    for seed in VERTEX_SEEDS:
        data = _vertex_scene(seed)
        scene = phongfit.load_scene(data)
        lm = scene.light_model
        seen |= {f"local_viewer={lm.local_viewer}", f"two_side={lm.two_side}"}
        if np.any(lm.ambient[:3] > 1):
            seen.add("light_model ambient > 1")
        seen.add(f"{len(scene.lights)} lights")
        for raw, light in zip(data["lights"], scene.lights):
            seen |= {light.kind, f"frame={light.frame}", f"GL_LIGHT{light.index}"}
            if not light.enabled:
                seen.add("disabled light")
            if not np.allclose(light.model_matrix, np.eye(4)):
                seen.add("light model_matrix")
            if not light.directional and light.w != 1:
                seen.add("positional w != 1")
            if not light.directional and (light.linear_attenuation > 0 or light.quadratic_attenuation > 0):
                seen.add("attenuation")
            if light.directional and light.linear_attenuation > 0:
                seen.add("directional with attenuation")
            if light.spot and not light.directional:
                seen.add(
                    f"spot_exponent={light.spot_exponent:g}" if light.spot_exponent in (0, 128) else "spot_exponent"
                )
                if light.spot_cutoff == 90:
                    seen.add("spot_cutoff=90")
            if np.any(light.ambient[:3] < 0):
                seen.add("negative light ambient")
            for name in ("ambient", "diffuse", "specular"):
                if name in raw:
                    seen.add(f"light {name}")
                if np.any(getattr(light, name)[:3] > 1):
                    seen.add("light colour > 1")
        for raw, obj in zip(data["objects"], scene.objects):
            seen.add(f"normalize={obj.normalize}")
            seen.add("primitive " + raw["mesh"]["primitive"] if "primitive" in raw["mesh"] else "inline mesh")
            if "lights" in raw:
                seen.add("object lights subset" if len(raw["lights"]) < len(scene.lights) else "object lights all")
            s = np.linalg.svd(obj.model_matrix[:3, :3], compute_uv=False)
            if s.max() / s.min() > 1.2:
                seen.add("non-uniform scale")
            n = np.linalg.norm(obj.mesh.normals, axis=1)
            if np.any(np.abs(n - 1) > 0.05):
                seen.add("unnormalised normals")
            for material in (obj.material, obj.back_material):
                seen.add(f"shininess={material.shininess:g}" if material.shininess in (0, 128) else "shininess")
                if np.any(material.emission[:3] > 0):
                    seen.add("emission")
                if np.any(material.diffuse[:3] > 1) or np.any(material.specular[:3] > 1):
                    seen.add("material colour > 1")
                if material.diffuse[3] < 1:
                    seen.add("diffuse alpha < 1")
            if not _same_material(obj.back_material, obj.material):
                seen.add("back_material")
            if "ambient_and_diffuse" in raw["material"]:
                seen.add("ambient_and_diffuse")
    wanted = {
        "directional",
        "point",
        "spot",
        "frame=eye",
        "frame=world",
        *(f"GL_LIGHT{i}" for i in range(8)),
        "8 lights",
        "1 lights",
        "disabled light",
        "light model_matrix",
        "positional w != 1",
        "attenuation",
        "directional with attenuation",
        "spot_exponent=0",
        "spot_exponent=128",
        "spot_exponent",
        "spot_cutoff=90",
        "light colour > 1",
        "negative light ambient",
        "light ambient",
        "light diffuse",
        "light specular",
        "local_viewer=True",
        "local_viewer=False",
        "two_side=True",
        "two_side=False",
        "light_model ambient > 1",
        "normalize=True",
        "normalize=False",
        "normalize=rescale",
        "non-uniform scale",
        "unnormalised normals",
        "inline mesh",
        *(f"primitive {p}" for p in ("sphere", "torus", "box", "cylinder", "plane")),
        "object lights subset",
        "shininess=0",
        "shininess=128",
        "shininess",
        "emission",
        "material colour > 1",
        "diffuse alpha < 1",
        "back_material",
        "ambient_and_diffuse",
    }
    missing = wanted - seen
    print(f"\n[coverage] {len(seen)} features seen in {len(VERTEX_SEEDS)} scenes")
    assert not missing, f"generated scenes never exercise: {sorted(missing)}"


@pytest.mark.mesa
def test_camera_matrices_match_glu_lookat_and_perspective():
    """The harness loads phongfit's view and projection matrices; check them against GLU's own."""
    cameras = [phongfit.default_scene().camera, phongfit.load_scene(scene_gen.two_sided_scene()).camera]
    cameras += [phongfit.load_scene(_vertex_scene(seed)).camera for seed in VERTEX_SEEDS[:6]]
    cameras += [
        phongfit.load_scene(
            {
                "camera": {
                    "eye": [1.0, -2.0, 3.0],
                    "center": [0.5, 0.5, 0.5],
                    "up": [0.3, 0.0, 1.0],
                    "fovy": 75.0,
                    "aspect": 2.5,
                    "near": 0.1,
                    "far": 500.0,
                }
            }
        ).camera
    ]
    try:
        pairs = [(c, gl.glu_camera_matrices(c)) for c in cameras]
    except RuntimeError as error:
        pytest.skip(str(error))
    view_err = max(np.abs(c.view_matrix() - v).max() / max(1.0, np.abs(v).max()) for c, (v, _) in pairs)
    proj_err = max(np.abs(c.projection_matrix() - p).max() / max(1.0, np.abs(p).max()) for c, (_, p) in pairs)
    print(
        f"\n[camera] {len(pairs)} cameras: view vs gluLookAt {view_err:.1e}, "
        f"projection vs gluPerspective {proj_err:.1e} (relative)"
    )
    assert view_err < 1e-5 and proj_err < 1e-5


@pytest.mark.mesa
def test_gl_reference_refuses_the_phong_specular_model():
    scene = phongfit.load_scene(
        {"light_model": {"specular": "phong"}, "lights": [{}], "objects": [{"mesh": {"primitive": "plane"}}]}
    )
    with pytest.raises(ValueError, match="blinn"):
        gl.gl_shade_vertices(scene)


# -- known differences, each pinned by a minimal scene ----------------------------------------------


def _single_light_scene(light: dict, material: dict, back_material: dict | None = None, two_side=False, n=300):
    rng = np.random.default_rng(3)
    mesh = scene_gen._inline_mesh(rng, n)
    mesh["normals"] = (np.asarray(mesh["normals"]) / np.linalg.norm(mesh["normals"], axis=1, keepdims=True)).tolist()
    obj = {"mesh": mesh, "material": material}
    if back_material is not None:
        obj["back_material"] = back_material
    return phongfit.load_scene(
        {
            "camera": {"eye": [0.0, 0.0, 10.0]},
            "light_model": {"ambient": [0.0, 0.0, 0.0, 1.0], "two_side": two_side},
            "lights": [light],
            "objects": [obj],
        }
    )


_AMBIENT_ONLY = {"ambient": [0.5, 0.5, 0.5, 1.0], "diffuse": [0.0, 0.0, 0.0, 1.0]}
_SPECULAR_ONLY = {
    "ambient": [0.0, 0.0, 0.0, 1.0],
    "diffuse": [0.0, 0.0, 0.0, 1.0],
    "specular": [0.5, 0.5, 0.5, 1.0],
    "shininess": 0.0,
}


@pytest.mark.mesa
def test_directional_light_with_spot_cutoff_matches_mesa():
    # GL 2.1's spot_i has no condition on w: s = (-P^)·ŝ = 0.992 > cos(40°) gives 0.5·s^3
    light = {
        "index": 0,
        "position": [0.3, 0.4, 1.0, 0.0],
        "spot_direction": [-0.2, -0.5, -1.0],
        "spot_cutoff": 40.0,
        "spot_exponent": 3.0,
        "ambient": [1.0, 1.0, 1.0, 1.0],
        "diffuse": [0.0, 0.0, 0.0, 1.0],
        "specular": [0.0, 0.0, 0.0, 1.0],
    }
    scene = _single_light_scene(light, _AMBIENT_ONLY)
    ((mesa, _),) = gl.gl_shade_vertices(scene)
    ((ours, _),) = phongfit.shade_vertices(scene)
    p = np.array([0.3, 0.4, 1.0]) / np.linalg.norm([0.3, 0.4, 1.0])
    s = -p @ (np.array([-0.2, -0.5, -1.0]) / np.linalg.norm([-0.2, -0.5, -1.0]))
    print(f"\n[directional spot] Mesa {mesa[0, 0]:.6f} (0.5·s^3 = {0.5 * s**3:.6f}), phongfit {ours[0, 0]:.6f}")
    assert np.abs(mesa[:, 0] - 0.5 * s**3).max() < 1e-5  # the harness reads what GL specifies
    assert np.abs(mesa - ours).max() <= VERTEX_TOLERANCE


def _nl_nh(scene):
    obj = scene.objects[0]
    eye, n = scene_gen.lit_normals(scene, obj)
    light = scene.lights[0]
    to = light.position / light.w - eye if light.w else np.broadcast_to(light.position, eye.shape)
    L = to / np.linalg.norm(to, axis=1, keepdims=True)
    h = L + [0.0, 0.0, 1.0]
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    dist = np.linalg.norm(light.position / light.w - eye, axis=1) if light.w else None
    return np.einsum("ij,ij->i", n, L), np.einsum("ij,ij->i", n, h), dist


@pytest.mark.mesa
def test_zero_shininess_beside_a_nonzero_back_shininess_matches_mesa():
    """With TWO_SIDE on and only the other side's shininess non-zero, Mesa's program runs LIT,
    whose max(n·h, 0)^0 is 0 where n·h <= 0 (GL's text reads 1 wherever n·L > 0); phongfit
    gives Mesa's 0 there, and 1 where n·h > 0."""
    light = {"index": 0, "position": [0.63, -1.2, 0.41, 0.0], "specular": [1.0, 1.0, 1.0, 1.0]}
    scene = _single_light_scene(light, _SPECULAR_ONLY, dict(_SPECULAR_ONLY, shininess=10.0), two_side=True)
    ((mesa, _),) = gl.gl_shade_vertices(scene)
    ((ours, _),) = phongfit.shade_vertices(scene)
    nl, nh, _ = _nl_nh(scene)
    dark = (nl > 1e-4) & (nh < -1e-4)
    lit = (nl > 1e-4) & (nh > 1e-4)
    print(
        f"\n[shininess 0 through LIT] {dark.sum()} vertices with n·L > 0 >= n·h: "
        f"Mesa {np.unique(mesa[dark, 0].round(4))}, phongfit {np.unique(ours[dark, 0].round(4))}"
    )
    assert dark.sum() > 10 and lit.sum() > 10
    assert np.allclose(mesa[dark, 0], 0.0) and np.allclose(mesa[lit, 0], 0.5)
    assert np.abs(mesa - ours)[(np.abs(nl) > 1e-4) & (np.abs(nh) > 1e-4)].max() <= VERTEX_TOLERANCE


_ATTENUATED = {
    "position": {"position": [1.0, 2.0, 13.0, 1.0], "linear_attenuation": 0.1},
    "spot": {"position": [1.0, 2.0, 13.0, 1.0], "spot_direction": [-0.1, -0.2, -1.0], "spot_cutoff": 60.0},
    "directional spot": {"position": [0.1, 0.2, 1.0, 0.0], "spot_direction": [-0.1, -0.2, -1.0], "spot_cutoff": 60.0},
    "constant": {"position": [1.0, 2.0, 13.0, 1.0], "constant_attenuation": 2.0},
    "unattenuated": {"position": [1.0, 2.0, 13.0, 1.0]},
}


@pytest.mark.mesa
@pytest.mark.parametrize("kind", sorted(_ATTENUATED))
def test_zero_shininess_with_an_attenuated_light_matches_mesa(kind):
    """With shininess 0 on every side, Mesa's program has no power (its "shininess is zero"
    key), and for a light it attenuates (a spot, or positional with k != (1, 0, 0)) it runs LIT
    on (n·L, n·L, n·L, n·L): the specular term is att·spot·(n·L)^(n·L), not GL's att·spot. For
    any other light it is att·spot wherever n·L > 0. phongfit gives Mesa's value in each case,
    and its derivatives there are finite."""
    light = dict(
        _ATTENUATED[kind],
        index=0,
        ambient=[0.0, 0.0, 0.0, 1.0],
        diffuse=[0.0, 0.0, 0.0, 1.0],
        specular=[1.0, 1.0, 1.0, 1.0],
    )
    scene = _single_light_scene(light, _SPECULAR_ONLY)
    ((mesa, _),) = gl.gl_shade_vertices(scene)
    ((ours, _),) = phongfit.shade_vertices(scene)
    nl, _, _ = _nl_nh(scene)
    lit = nl > 1e-4
    print(f"\n[shininess 0, {kind} light] {lit.sum()} lit vertices: Mesa vs phongfit {np.abs(mesa - ours).max():.1e}")
    assert lit.sum() > 10
    assert np.abs(mesa - ours)[np.abs(nl) > 1e-4].max() <= VERTEX_TOLERANCE
    free = ["lights.0.position", "objects.0.material.shininess"]
    values, render = phongfit.parametrize(scene, free)
    jacobian = jax.jacfwd(render)(values)
    assert all(np.all(np.isfinite(np.asarray(j))) for j in jax.tree_util.tree_leaves(jacobian))


_FULL_MATERIAL = {
    "ambient": [0.2, 0.3, 0.1, 1.0],
    "diffuse": [0.5, 0.4, 0.6, 1.0],
    "specular": [0.7, 0.7, 0.5, 1.0],
    "emission": [0.05, 0.0, 0.02, 1.0],
    "shininess": 20.0,
}
_SPOT = {"position": [0.5, 1.0, 12.0, 1.0], "spot_direction": [-0.05, -0.1, -1.0], "spot_cutoff": 60.0}
_EDGES = {
    "shininess 0": ({}, {"shininess": 0.0}),
    "shininess 128": ({}, {"shininess": 128.0}),
    "spot exponent 0": (dict(_SPOT, spot_exponent=0.0), {}),
    "spot exponent 128": (dict(_SPOT, spot_exponent=128.0), {}),
    "cutoff 0": (dict(_SPOT, spot_cutoff=0.0), {}),
    "cutoff 90": (dict(_SPOT, spot_cutoff=90.0), {}),
    "cutoff 180": (dict(_SPOT, spot_cutoff=180.0), {}),
    "k0 0, k1 1": ({"constant_attenuation": 0.0, "linear_attenuation": 1.0}, {}),
    "k0 0, k2 1": ({"constant_attenuation": 0.0, "quadratic_attenuation": 1.0}, {}),
    "k0 0, k1 and k2": ({"constant_attenuation": 0.0, "linear_attenuation": 0.2, "quadratic_attenuation": 0.01}, {}),
    "w 0 with a spot": (
        {"position": [0.1, 0.2, 1.0, 0.0], "spot_direction": [-0.1, -0.2, -1.0], "spot_cutoff": 30.0},
        {},
    ),
    "colours 0": (
        {"diffuse": [0.0, 0.0, 0.0, 1.0]},
        {"specular": [0.0, 0.0, 0.0, 1.0], "ambient": [0.0, 0.0, 0.0, 1.0]},
    ),
    "colours over 1": (
        {"diffuse": [3.0, 1.5, 2.0, 1.0], "specular": [4.0, 4.0, 4.0, 1.0]},
        {"emission": [0.0, 1.2, 0.0, 1.0]},
    ),
}


@pytest.mark.mesa
@pytest.mark.parametrize("edge", list(_EDGES))
def test_every_key_at_the_ends_of_its_range_matches_mesa(edge):
    """Each value at an exact end of its range (GL's, or 0 and over 1 for colours), on a light
    and a material that light every term: per-vertex colours equal Mesa's, the margins at the
    equation's kinks aside."""
    light_keys, material_keys = _EDGES[edge]
    light = {"index": 0, "position": [2.0, 3.0, 12.0, 1.0], "specular": [1.0, 1.0, 1.0, 1.0], **light_keys}
    scene = _single_light_scene(light, dict(_FULL_MATERIAL, **material_keys))
    stats = _compare_vertices(scene, edge)
    print(f"\n[{edge}] {stats['compared']} of {stats['vertices']} compared: max |diff| {stats['max']:.1e}")
    assert stats["compared"] > 300
    assert stats["max"] <= VERTEX_TOLERANCE, stats["worst"]


# -- images --------------------------------------------------------------------------------------


def _phongfit_ids(scene):
    """phongfit's own visibility: (object, face, clockwise) per pixel, -1 where nothing."""
    view = scene.camera.view_matrix()
    vis = trace(scene.camera, [(o.mesh.vertices, o.mesh.faces, view @ o.model_matrix) for o in scene.objects])
    size = scene.camera.height * scene.camera.width
    obj, face, clockwise = np.full(size, -1), np.full(size, -1), np.zeros(size, bool)
    obj[vis.pixel] = vis.object
    clockwise[vis.pixel] = vis.clockwise
    for k, o in enumerate(scene.objects):
        index = {tuple(f): i for i, f in enumerate(o.mesh.faces.tolist())}
        mine = vis.object == k
        face[vis.pixel[mine]] = [index[tuple(v)] for v in vis.vertices[mine].tolist()]
    shape = (scene.camera.height, scene.camera.width)
    return obj.reshape(shape), face.reshape(shape), clockwise.reshape(shape)


def _compare_image(scene, label: str, *, min_pixels: int = 500, min_back: int = 0) -> dict:
    ours = phongfit.render(scene)
    mesa = gl.gl_render_uint8(scene)
    mesa_obj, mesa_face = gl.gl_triangle_ids(scene)
    our_obj, our_face, clockwise = _phongfit_ids(scene)
    inner = gl.interior_pixels(mesa_obj) & gl.interior_pixels(our_obj) & (mesa_obj == our_obj)
    same_face = inner & (mesa_face == our_face)
    # leave out triangles with a vertex the per-vertex comparison leaves out (kinks, Mesa quirks)
    usable = np.zeros_like(inner)
    back = clockwise & scene.light_model.two_side
    for k, obj in enumerate(scene.objects):
        ok_front, ok_back, _ = scene_gen.comparable_vertices(scene, obj)
        corners = obj.mesh.faces[:, 2:] if obj.shade_model == "flat" else obj.mesh.faces
        face_ok = np.stack([ok_front[corners].all(axis=1), ok_back[corners].all(axis=1)])
        mine = same_face & (our_obj == k)
        usable[mine] = face_ok[back[mine].astype(int), our_face[mine]]
    compared = same_face & usable
    background = (mesa_obj < 0) & (our_obj < 0)
    steps = np.abs(np.round(255.0 * ours).astype(int) - mesa.astype(int)).max(axis=-1)
    covered = (mesa_obj >= 0) | (our_obj >= 0)
    coverage_differs = int((mesa_obj != our_obj).sum())
    stats = {
        "compared": int(compared.sum()),
        "back_facing": int((compared & back).sum()),
        "max_steps": int(steps[compared].max(initial=0)),
        "over_one": int((steps[compared] > 1).sum()),
        "face_differs": int((inner & ~same_face).sum()),
        "left_out": int((same_face & ~usable).sum()),
        "background": int(background.sum()),
        "background_max": int(steps[background].max(initial=0)),
        "coverage_differs": coverage_differs,
        "covered": int(covered.sum()),
    }
    print(
        f"\n[image {label}] {scene.camera.width}x{scene.camera.height}: compared {stats['compared']} inner pixels "
        f"({stats['back_facing']} back-facing), max {stats['max_steps']} steps, {stats['over_one']} over 1; "
        f"background {stats['background']} px max {stats['background_max']}; other triangle in Mesa "
        f"{stats['face_differs']}; left out (kinks) {stats['left_out']}; object coverage differs on "
        f"{coverage_differs}/{stats['covered']} covered px"
    )
    if stats["over_one"]:
        bad = np.argwhere(compared & (steps > 1))[0]
        print(
            f"  first pixel over 1 step: {tuple(bad)} ours {np.round(255 * ours[tuple(bad)])}, Mesa {mesa[tuple(bad)]}"
        )
    assert stats["compared"] >= min_pixels
    assert stats["back_facing"] >= min_back
    assert stats["max_steps"] <= 1, stats
    assert stats["background_max"] == 0
    assert stats["face_differs"] <= 0.002 * stats["compared"] + 2
    assert coverage_differs <= 0.05 * stats["covered"] + 10
    return stats


@pytest.mark.mesa
def test_image_shaded_cylinder_smooth_matches_mesa():
    _compare_image(phongfit.default_scene(), "ShadedCylinder smooth", min_pixels=5000)


@pytest.mark.mesa
def test_image_shaded_cylinder_flat_matches_mesa():
    scene = phongfit.default_scene()
    scene = dataclasses.replace(scene, objects=tuple(dataclasses.replace(o, shade_model="flat") for o in scene.objects))
    _compare_image(scene, "ShadedCylinder flat", min_pixels=5000)


@pytest.mark.mesa
def test_image_two_sided_back_faces_match_mesa():
    """The open cylinder from above (its inside shows) and a plane turned away from the camera."""
    scene = phongfit.load_scene(scene_gen.two_sided_scene())
    _compare_image(scene, "two-sided: open cylinder + plane from behind", min_pixels=2000, min_back=1000)


@pytest.mark.mesa
def test_image_subdivided_floor_under_a_spot_matches_mesa():
    """examples/spot_on_floor.toml: a plane of 16 × 16 cells, the spot carried by its vertices."""
    scene = phongfit.load_scene(
        os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples", "spot_on_floor.toml")
    )
    _compare_image(scene, "spot on a subdivided floor", min_pixels=2000)


@pytest.mark.mesa
@pytest.mark.parametrize("seed", IMAGE_SEEDS)
def test_image_generated_spheres_tori_boxes_match_mesa(seed):
    scene = phongfit.load_scene(scene_gen.image_scene(seed))
    _compare_image(scene, f"generated seed {seed} (sphere, torus, box, cylinder; 5 lights)", min_pixels=1000)
