"""Mitsuba scene files: `load_scene` (versions 0.x to 3.x) and `save_scene` (3.0 XML)."""

from ._load import load_scene as load_scene
from ._save import save_scene as save_scene
from ._tables import CONDUCTORS as CONDUCTORS
from ._tables import IORS as IORS
from ._xml import SceneFileError as SceneFileError
from ._xml import SceneFileWarning as SceneFileWarning
from ._xml import parse_file as parse_file
