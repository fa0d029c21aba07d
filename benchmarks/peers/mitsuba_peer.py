"""Mitsuba 3's side of the peers benchmark, the way its inverse-rendering tutorials do it: the
task's sphere in `mi.load_dict` with a `roughplastic` BSDF (GGX roughness alpha 0.2), a point
light and the `direct` integrator on the CPU variant `llvm_ad_rgb`; the target its own render at
the truth (512 samples per pixel); the parameters through `mi.traverse`, `mi.ad.Adam`, and a loop
that renders (4 samples per pixel, a new seed each step), takes the mean squared error, calls
`dr.backward`, steps, clamps alpha and updates the scene, until the relative error is below
the task's tolerance or `--max-steps`.

    python mitsuba_peer.py target OUT.npy [--size N]
    python mitsuba_peer.py fit TARGET.npy [--size N] [--lr LR] [--max-steps N] [--repeats R]

`fit` reports what phongfit_peer.py does. Dr.Jit keeps its compiled kernels in ~/.drjit: the
runner points HOME at a folder of its own to start that cache empty. Without Mitsuba (pip
install mitsuba) or LLVM for its CPU variant (Debian: libllvm19, and DRJIT_LIBLLVM_PATH; Dr.Jit
aborts with LLVM 15), the report says `skipped` and why.
"""

import argparse
import os
import pathlib
import time

start = time.perf_counter()

import numpy as np  # noqa: E402
import task  # noqa: E402

LIBLLVM = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"
ALPHA = 0.2
TARGET_SPP, SPP = 512, 4
POSITION_KEY, ALPHA_KEY = "light.position", "sphere.bsdf.alpha"


def import_mitsuba():
    """Mitsuba and Dr.Jit with the llvm_ad_rgb variant set, or the reason they are not there."""
    if pathlib.Path(LIBLLVM).is_file():
        os.environ.setdefault("DRJIT_LIBLLVM_PATH", LIBLLVM)
    try:
        import drjit as dr
        import mitsuba as mi

        mi.set_variant("llvm_ad_rgb")
    except (ImportError, AttributeError, RuntimeError) as error:
        return None, None, f"Mitsuba 3's llvm_ad_rgb did not load ({error}); pip install mitsuba, and LLVM 19"
    return mi, dr, None


def scene_dict(mi, size: int) -> dict:
    return {
        "type": "scene",
        "integrator": {"type": "direct"},
        "sensor": {
            "type": "perspective",
            "fov": task.FOVY,
            "fov_axis": "y",
            "to_world": mi.ScalarTransform4f().look_at(origin=task.EYE, target=[0, 0, 0], up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": size, "height": size, "rfilter": {"type": "box"}},
        },
        "sphere": {
            "type": "sphere",
            "radius": task.RADIUS,
            "bsdf": {
                "type": "roughplastic",
                "distribution": "ggx",
                "alpha": ALPHA,
                "diffuse_reflectance": {"type": "rgb", "value": task.DIFFUSE},
            },
        },
        "light": {
            "type": "point",
            "position": task.POSITION.tolist(),
            "intensity": {"type": "rgb", "value": [np.pi * task.LIGHT] * 3},
        },
    }


def fit(mi, dr, scene, params, target, lr: float, max_steps: int) -> tuple[int, float]:
    """Adam from the start until the relative error is below the tolerance: (steps, error)."""
    opt = mi.ad.Adam(lr=lr)
    opt[POSITION_KEY] = mi.Point3f(*(task.START * task.POSITION).tolist())
    opt[ALPHA_KEY] = mi.Float(task.START * ALPHA)
    params.update(opt)
    for step in range(1, max_steps + 1):
        image = mi.render(scene, params, spp=SPP, seed=step)
        loss = dr.mean(dr.square(image - target))
        dr.backward(loss)
        opt.step()
        opt[ALPHA_KEY] = dr.clip(opt[ALPHA_KEY], 0.001, 1.0)
        params.update(opt)
        error = task.relative_error(np.ravel(params[POSITION_KEY]), params[ALPHA_KEY][0], ALPHA)
        if error < task.TOLERANCE:
            break
    return step, error


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["target", "fit"])
    parser.add_argument("path", help="the target's .npy file: written by `target`, read by `fit`")
    parser.add_argument("--size", type=int, default=task.SIZE, help="the image's width and height")
    parser.add_argument("--lr", type=float, default=0.05, help="Adam's learning rate (the tutorials' 0.05)")
    parser.add_argument("--max-steps", type=int, default=1000, help="the most Adam steps")
    parser.add_argument("--repeats", type=int, default=3, help="warm fits after the first (0: none)")
    args = parser.parse_args()
    mi, dr, missing = import_mitsuba()
    if missing:
        task.report(skipped=missing)
        return
    imported = time.perf_counter() - start
    scene = mi.load_dict(scene_dict(mi, args.size))
    if args.what == "target":
        np.save(args.path, np.asarray(mi.render(scene, spp=TARGET_SPP)))
        return
    params = mi.traverse(scene)
    target = mi.TensorXf(np.load(args.path))
    steps, error = fit(mi, dr, scene, params, target, args.lr, args.max_steps)
    cold_end = time.time()
    row = {
        "import_s": imported,
        "first_fit_s": time.perf_counter() - start - imported,
        "cold_end": cold_end,
        "steps": steps,
        "error": error,
        "versions": f"mitsuba {mi.__version__}, drjit {dr.__version__} ({mi.variant()})",
    }
    if args.repeats:
        row["warm_s"] = task.median_time(
            lambda: fit(mi, dr, scene, params, target, args.lr, args.max_steps), args.repeats
        )

        def render():
            with dr.suspend_grad():
                dr.eval(mi.render(scene, spp=SPP))

        render()
        row["forward_s"] = task.median_time(render, 10)
    task.report(**row)


if __name__ == "__main__":
    main()
