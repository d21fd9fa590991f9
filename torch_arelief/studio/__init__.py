"""The painting interface: ``arelief studio``, a local web page to paint the ARM with direct feedback.

The server (:mod:`.server`, Starlette + uvicorn, the ``studio`` extra)
rasterises the view and computes the descriptor ``S`` and what each style
needs per pixel (:mod:`.views`); the page (``static/``: plain HTML, CSS and
JavaScript modules, WebGL2 shaders) does the ARM lookup and the style for
every brush stroke, with the same math and conventions as the torch modules.
Only a change of view, mesh, sigma or scale goes back to the server.
A blend-shape sequence (:mod:`.blend`, ``arelief studio --blend A B C``) is sent once with
every sampled frame's per-frame curvature and played in the page.

Importing this package is cheap; the web framework loads when a server is made.
"""

from __future__ import annotations

from .._lazy import lazy_attributes

__all__ = ["StudioState", "StudioServer", "create_app"]
_LAZY = {name: "server" for name in __all__}

__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())
