"""Mitsuba scene files for jaxmis: `load_scene(path)` and `save_scene(scene, path)`.

The implementation lives in `jaxmis.scenefile`; see `load_scene` for what is supported.
Every problem is reported with the file and line it comes from: a `SceneFileError`
(a `ValueError`) for what cannot be loaded or would render differently from Mitsuba, a
`SceneFileWarning` for parameters that are ignored or approximated.
"""

from .scenefile import CONDUCTORS as CONDUCTORS
from .scenefile import IORS as IORS
from .scenefile import SceneFileError as SceneFileError
from .scenefile import SceneFileWarning as SceneFileWarning
from .scenefile import load_scene as load_scene
from .scenefile import parse_file as parse_file
from .scenefile import save_scene as save_scene
