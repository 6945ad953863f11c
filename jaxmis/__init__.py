"""jaxmis: optimal multiple importance sampling in JAX.

The renderer's short public surface (see the README's Python example):

- `load_scene(name_or_path)`: a built-in scene by name or a Mitsuba `.xml` file;
- `RenderConfig(...)`: what to render and how, every field checked as the command line
  checks its options;
- `render_scene(scene, config)`: the render, a `RenderResult` with `.image` `[H, W, 3]`,
  `.layers` (name -> `[H, W, ...]`) and `.stats` (the sidecar's metadata);
- `write_render(result, path)`: the image (`.exr`, `.npy`, `.png`) and its JSON sidecar.

The library itself lives in the submodules (`jaxmis.weights`, `jaxmis.solve`,
`jaxmis.estimators`, `jaxmis.fit`, `jaxmis.toy`, `jaxmis.geometry`, `jaxmis.render`,
`jaxmis.mitsuba`). `jaxmis.render` is the renderer's package, so the render function is
`render_scene` here (`jaxmis.render.render.render` in its module, which also renders when
called). The names are loaded
on first use, so `import jaxmis` (and the command line) stays light.
"""

import importlib

_PUBLIC = {
    "load_scene": ("jaxmis.render.command", "load_any_scene"),
    "RenderConfig": ("jaxmis.render.render", "RenderConfig"),
    "RenderResult": ("jaxmis.render.render", "RenderResult"),
    "render_scene": ("jaxmis.render.render", "render"),
    "write_render": ("jaxmis.render.output", "write_render"),
}

__all__ = list(_PUBLIC)


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'jaxmis' has no attribute {name!r}")
    module, attribute = _PUBLIC[name]
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
