"""Render a target that phongfit's model did not make: fitting/mitsuba_lambert_sphere.toml's view,
a Lambertian sphere under one point light, drawn by Mitsuba 3 instead of phongfit.

Mitsuba traces a true sphere, lights every point of it (not GL's vertices) and averages each
pixel's area (1024 stratified samples, seed 0; phongfit samples the pixel centre), so fitting
phongfit's tessellated, Gouraud-shaded sphere to it leaves spatially correlated residuals: a
target for the standard errors under model mismatch (issue 13). The camera, light and material
are the problem's scene file's, with the light at the problem's [truth]; only the terms both
renderers share are used:

    Mitsuba: (albedo / π) · I · cos θ / d²      (diffuse BSDF, point light of intensity I)
    GL:      light.diffuse · material.diffuse · cos θ / (k0 + k1·d + k2·d²)

so the scene has k0 = k1 = 0, k2 = 1, no ambient, specular or emission, albedo = the material's
diffuse colour and I = π · the light's diffuse colour. The output is linear float RGBA (alpha:
the pixel's coverage) in OUT_DIR/foreign/lambert_sphere_mitsuba.exr. The script checks the
match first: against phongfit's per-pixel render of a finely tessellated sphere the fully covered
pixels must agree to 0.01; it prints that and the difference from the problem's own scene.

Needs Mitsuba 3 (pip install mitsuba drjit) and, for its CPU variant llvm_ad_rgb, LLVM 19
(Debian: apt-get install libllvm19; DRJIT_LIBLLVM_PATH, default the Debian library below; Dr.Jit
aborts with LLVM 15). Same machine, same bits; another CPU may round the last bits differently.

Run: python data_synthetic/make_foreign.py [OUT_DIR] [--force]   (OUT_DIR: data_synthetic/)
"""

import copy
import os
import pathlib
import sys
import tomllib

import numpy as np

import phongfit

HERE = pathlib.Path(__file__).resolve().parent
PROBLEM = HERE.parent / "fitting" / "mitsuba_lambert_sphere.toml"
NAME = pathlib.Path("foreign") / "lambert_sphere_mitsuba.exr"
LIBLLVM = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"
SAMPLES = 1024  # per pixel, a 32 x 32 stratified grid: interior noise under 1e-4 (seed 0 vs 1)
SEED = 0
CAMERA_TOLERANCE = 0.01  # fully covered pixels vs phongfit's per-pixel fine sphere


def import_mitsuba():
    """Mitsuba 3 with its CPU variant set, or SystemExit saying what to install."""
    if pathlib.Path(LIBLLVM).is_file():
        os.environ.setdefault("DRJIT_LIBLLVM_PATH", LIBLLVM)
    try:
        import mitsuba as mi
    except ImportError as error:
        sys.exit(f"make_foreign.py: needs Mitsuba 3 ({error}); pip install mitsuba drjit")
    try:
        mi.set_variant("llvm_ad_rgb")
    except (ImportError, AttributeError, RuntimeError) as error:
        sys.exit(
            f"make_foreign.py: Mitsuba's llvm_ad_rgb variant did not load ({error}); it needs LLVM 19 "
            f"(apt-get install libllvm19) and DRJIT_LIBLLVM_PATH={LIBLLVM}"
        )
    return mi


def problem_scene() -> tuple[dict, np.ndarray]:
    """The problem's scene file as data with its light at the true position, and that position."""
    problem = tomllib.loads(PROBLEM.read_text(encoding="utf-8"))
    (view,) = problem["views"]
    if set(view) != {"scene", "target"}:
        raise ValueError(f"{PROBLEM}: the view may have only a scene and a target; got {sorted(view)}")
    data = tomllib.loads((PROBLEM.parent / view["scene"]).read_text(encoding="utf-8"))
    truth = np.asarray(problem["truth"]["lights.0.position"], dtype=float)
    data["lights"][0]["position"] = [*truth.tolist(), 1.0]
    return data, truth


def require(condition: bool, what: str) -> None:
    if not condition:
        raise ValueError(f"{PROBLEM}'s scene: {what}, or Mitsuba's image would not be the same lighting")


def sphere(scene: phongfit.Scene) -> tuple[np.ndarray, float]:
    """The one object's centre and radius; only a sphere under a translation is translated."""
    require(len(scene.objects) == 1, "one object")
    (obj,) = scene.objects
    mesh = obj.mesh_source
    require(isinstance(mesh, dict) and mesh.get("primitive") == "sphere", "the object is a sphere primitive")
    translation = np.allclose(obj.model_matrix[:3, :3], np.eye(3)) and np.allclose(obj.model_matrix[3], [0, 0, 0, 1])
    require(translation, "the sphere's model matrix is a translation")
    return obj.model_matrix[:3, 3], float(mesh.get("radius", 1.0))


def check_lambertian(scene: phongfit.Scene) -> None:
    """Only GL's diffuse term of one world-frame point light with 1/d² falloff."""
    require(len(scene.lights) == 1, "one light")
    light, material = scene.lights[0], scene.objects[0].material
    require(light.frame == "world" and not light.directional and not light.spot, "a world-frame point light")
    attenuation = [light.constant_attenuation, light.linear_attenuation, light.quadratic_attenuation]
    require(np.allclose(attenuation, [0, 0, 1]), "attenuation 0, 0, 1")
    require(np.allclose(np.asarray(scene.light_model.ambient)[:3], 0), "no global ambient")
    require(np.allclose(np.asarray(light.ambient)[:3], 0), "no light ambient")
    for key in ("ambient", "specular", "emission"):
        require(np.allclose(np.asarray(getattr(material, key))[:3], 0), f"material {key} 0")
    require(not np.any(np.asarray(scene.camera.clear_color)), "a clear colour of 0 (Mitsuba's background)")


def mitsuba_scene(mi, scene: phongfit.Scene, light_position: np.ndarray) -> dict:
    """The scene for mi.load_dict: gluLookAt and gluPerspective's camera (fovy is the vertical
    angle: fov_axis "y"), a box filter over each pixel, the direct integrator, no environment."""
    check_lambertian(scene)
    camera, light = scene.camera, scene.lights[0]
    require(np.isclose(camera.aspect, camera.width / camera.height), "aspect = width / height")
    centre, radius = sphere(scene)
    albedo = np.asarray(scene.objects[0].material.diffuse, dtype=float)[:3]
    intensity = np.pi * np.asarray(light.diffuse, dtype=float)[:3]
    look_at = mi.ScalarTransform4f().look_at(
        origin=camera.eye.tolist(), target=camera.center.tolist(), up=camera.up.tolist()
    )
    return {
        "type": "scene",
        "integrator": {"type": "direct"},
        "sensor": {
            "type": "perspective",
            "fov": float(camera.fovy),
            "fov_axis": "y",
            "near_clip": float(camera.near),
            "far_clip": float(camera.far),
            "to_world": look_at,
            "sampler": {"type": "stratified", "sample_count": SAMPLES},
            "film": {
                "type": "hdrfilm",
                "width": camera.width,
                "height": camera.height,
                "pixel_format": "rgba",
                "rfilter": {"type": "box"},
            },
        },
        "sphere": {
            "type": "sphere",
            "center": centre.tolist(),
            "radius": radius,
            "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo.tolist()}},
        },
        "light": {
            "type": "point",
            "position": light_position.tolist(),
            "intensity": {"type": "rgb", "value": intensity.tolist()},
        },
    }


def render_mitsuba(mi, scene: phongfit.Scene, light_position: np.ndarray) -> np.ndarray:
    image = mi.render(mi.load_dict(mitsuba_scene(mi, scene, light_position)), spp=SAMPLES, seed=SEED)
    return np.asarray(image, dtype=np.float32)


def fine_per_pixel(data: dict) -> dict:
    """The scene with its sphere finely tessellated and lit per pixel: what Mitsuba draws, but
    for the pixel-area average."""
    data = copy.deepcopy(data)
    data["objects"][0]["lighting"] = "pixel"
    data["objects"][0]["mesh"]["subdivisions"] = 6
    return data


def compare(name: str, image: np.ndarray, reference: np.ndarray) -> float:
    """Print where and how much `image` differs from phongfit's `reference` (the channels' largest
    difference per pixel); return the largest over the pixels both cover fully."""
    difference = np.abs(image[..., :3] - reference[..., :3]).max(axis=-1)
    covered = reference[..., 3] > 0
    interior = covered & (image[..., 3] > 0.999)
    row, column = np.unravel_index(np.argmax(difference), difference.shape)
    inside = np.where(interior, difference, 0)
    row_i, column_i = np.unravel_index(np.argmax(inside), difference.shape)
    print(
        f"{name}: max |Mitsuba - phongfit| {difference.max():.4f} at row {row}, column {column} "
        f"(Mitsuba's coverage there {image[row, column, 3]:.2f}); mean {difference.mean():.2e} over the image, "
        f"{difference[covered].mean():.2e} over phongfit's {covered.sum()} covered pixels; over the "
        f"{interior.sum()} fully covered: max {inside.max():.4f} at row {row_i}, column {column_i}, "
        f"mean {difference[interior].mean():.2e}"
    )
    return float(inside.max())


def main(argv: list[str]) -> None:
    force = "--force" in argv
    arguments = [a for a in argv if a != "--force"]
    out = (pathlib.Path(arguments[0]) if arguments else HERE) / NAME
    if out.exists() and not force:
        raise FileExistsError(f"{out}: exists; pass --force to replace it")
    mi = import_mitsuba()
    data, truth = problem_scene()
    scene = phongfit.load_scene(data)
    image = render_mitsuba(mi, scene, truth)
    lit = image[..., :3].max()
    print(
        f"Mitsuba {mi.__version__}, {mi.variant()}: {image.shape[1]}x{image.shape[0]}, {SAMPLES} spp, seed {SEED}; "
        f"light at {truth.tolist()}; brightest channel {lit:.3f}; coverage {image[..., 3].sum():.1f} pixels"
    )
    if not 0.3 < lit < 0.9:
        raise ValueError(f"the brightest channel is {lit:.3f}: choose the light's diffuse colour for 0.3-0.9")
    error = compare("vs phongfit per pixel, 6 subdivisions", image, phongfit.render(fine_per_pixel(data)))
    if error > CAMERA_TOLERANCE:
        raise ValueError(
            f"fully covered pixels differ by {error:.4f} (> {CAMERA_TOLERANCE}) from phongfit's per-pixel "
            "sphere: the cameras or the lighting do not match"
        )
    compare("vs the problem's scene (vertex lighting)", image, phongfit.render(scene))
    out.parent.mkdir(parents=True, exist_ok=True)
    phongfit.write_image(out, image, force=force)
    print(f"wrote {out} ({out.stat().st_size} bytes)")


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except (FileExistsError, ValueError) as error:
        sys.exit(f"make_foreign.py: {error}")
