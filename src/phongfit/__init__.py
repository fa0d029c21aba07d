"""phongfit: OpenGL's fixed-function lighting, exact and differentiable in JAX.

The public API, re-exported from the private modules that define it. Each name is imported on
first use, so that `import phongfit` (and the command's checks of its files, before any work)
loads no JAX."""

import importlib

# public name: the module that defines it
_API = {
    "Camera": "_camera",
    "enable_compilation_cache": "_compilation_cache",
    "Image": "_display",
    "ArgumentError": "_errors",
    "PhongfitError": "_errors",
    "SceneError": "_errors",
    "TargetEncodingWarning": "_errors",
    "LossyTargetWarning": "_errors",
    "Explanation": "_explain",
    "explain": "_explain",
    "format_explanations": "_explain",
    "FitOptions": "_fit",
    "FitResult": "_fit",
    "fit": "_fit",
    "fit_many": "_fit",
    "GradientCheck": "_gradcheck",
    "check_gradients": "_gradcheck",
    "Renderer": "_image",
    "prepare": "_image",
    "read_image": "_io",
    "write_image": "_io",
    "ShadingPoints": "_lighting",
    "shade": "_lighting",
    "Mesh": "_meshes",
    "parametrize": "_params",
    "FittingProblem": "_problems",
    "load_problem": "_problems",
    "render": "_render",
    "shade_vertices": "_render",
    "Scene": "_scene",
    "SceneObject": "_scene",
    "default_scene": "_scene",
    "load_scene": "_scene",
    "save_scene": "_scene",
    "scene_to_dict": "_scene",
    "Sensitivity": "_sensitivity",
    "sensitivity": "_sensitivity",
    "CameraResponse": "_state",
    "ColorMaterial": "_state",
    "Light": "_state",
    "Lighting": "_state",
    "LightModel": "_state",
    "Material": "_state",
    "to_jax": "_state",
}

__all__ = sorted(_API)
__version__ = "0.1.0"


def __getattr__(name: str):
    if name not in _API:
        raise AttributeError(f"module 'phongfit' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_API[name]}", __name__), name)
    globals()[name] = value  # once imported, an attribute like any other
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})
