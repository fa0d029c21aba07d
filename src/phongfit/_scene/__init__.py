"""The scene file: its vocabulary (`keys`), the model it is read into (`_model`), the reader
and the writer."""

from . import keys as keys
from ._model import Scene as Scene, SceneObject as SceneObject
from ._reader import default_scene as default_scene, load_scene as load_scene, with_camera as with_camera
from ._values import MAX_MAGNITUDE as MAX_MAGNITUDE
from ._writer import save_scene as save_scene, scene_to_dict as scene_to_dict, to_toml as to_toml
from .keys import FRAMES as FRAMES
