"""Write built-in scenes as Mitsuba 3 scene files, so that Mitsuba (or any loader) renders them.

Usage: python experiments/write_scenes.py [--out experiments/scenes] [NAME ...]
(default: `boards`, `boards-horizon` and `room`). Meshes that are not rectangles go to `meshes/` beside the XML
files as PLY. `tests/test_mitsuba_load.py` checks that the checked-in files match the
built-in scenes, so rerun this after changing one.
"""

import argparse
from pathlib import Path

from jaxmis.mitsuba import save_scene
from jaxmis.render.builtin import BUILTIN_SCENES, builtin_scene

SCENES = ("boards", "boards-horizon", "room")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"built-in scenes ({', '.join(BUILTIN_SCENES)}; default: "
                        f"{' '.join(SCENES)})")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "scenes")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.names or SCENES:
        path = args.out / f"{name}.xml"
        save_scene(builtin_scene(name), path)
        print(path)


if __name__ == "__main__":
    main()
