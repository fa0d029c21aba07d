"""phongfit's internals that its tests, benchmarks and tools reach into, in one place. Not a
stable API: names here change with the code. Everything a user needs is in `phongfit`."""

from . import _lighting as lighting  # noqa: F401 (the evaluator module, whose thresholds a test may change)
from ._cache import LRUCache as LRUCache
from ._cli import COMMANDS as COMMANDS, FLAGS as FLAGS, command as command, main as main
from ._compilation_cache import default_folder as default_cache_folder  # noqa: F401 (the command's cache folder)
from ._compile import PROGRAMS as PROGRAMS
from ._explain import GOOD_REDUCTION as GOOD_REDUCTION, candidate_groups as candidate_groups, gl_calls as gl_calls
from ._fit import (
    QUANTUM as QUANTUM,
    best_index as best_index,
    coarse as coarse,
    compiled_solver as compiled_solver,
    load_target as load_target,
    make_setup as make_setup,
    solver_of as solver_of,
)
from ._gradcheck import DEFAULT_STEP as DEFAULT_STEP, finite_difference_steps as finite_difference_steps
from ._image import build_renderer as build_renderer, vertex_points as vertex_points
from ._io import atomic_write_text as atomic_write_text
from ._least_squares import STATIONARY as STATIONARY, stationary as stationary
from ._lighting import LOOP_MIN_POINTS as LOOP_MIN_POINTS, shade_objects as shade_objects
from ._lossy import compression_of as compression_of, estimated_compression as estimated_compression
from ._params import flatten as flatten, resolve as resolve
from ._scene import with_camera as with_camera
from ._sensitivity import default_free as default_free
from ._transforms import Interval as Interval, NonNegative as NonNegative, Scaled as Scaled, UnitVector as UnitVector
from ._visibility import trace as trace
