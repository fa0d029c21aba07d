"""phongfit: OpenGL's fixed-function lighting, exact and differentiable in JAX."""

from ._camera import Camera as Camera
from ._compilation_cache import enable_compilation_cache as enable_compilation_cache
from ._errors import (
    ArgumentError as ArgumentError,
    SceneError as SceneError,
    TargetEncodingWarning as TargetEncodingWarning,
)
from ._explain import Explanation as Explanation, explain as explain, format_explanations as format_explanations
from ._fit import FitOptions as FitOptions, FitResult as FitResult, fit as fit, fit_many as fit_many
from ._gradcheck import GradientCheck as GradientCheck, check_gradients as check_gradients
from ._image import Renderer as Renderer, prepare as prepare
from ._io import read_image as read_image, write_image as write_image
from ._lighting import ShadingPoints as ShadingPoints, shade as shade
from ._meshes import Mesh as Mesh
from ._params import parametrize as parametrize
from ._problems import FittingProblem as FittingProblem, load_problem as load_problem
from ._render import render as render, shade_vertices as shade_vertices
from ._scene import (
    Scene as Scene,
    SceneObject as SceneObject,
    default_scene as default_scene,
    load_scene as load_scene,
    save_scene as save_scene,
    scene_to_dict as scene_to_dict,
)
from ._sensitivity import Sensitivity as Sensitivity, sensitivity as sensitivity
from ._state import (
    CameraResponse as CameraResponse,
    Light as Light,
    Lighting as Lighting,
    LightModel as LightModel,
    Material as Material,
    to_jax as to_jax,
)

__version__ = "0.1.0"
