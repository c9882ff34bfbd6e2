"""``neubtf view``: a material in the browser, its networks evaluated in a WebGL2 shader.

:mod:`.shader` generates the GLSL of a material from its weights file's header and
lays its arrays out for it; :mod:`.page` writes the self-contained page
(``app.js``, ``view.glsl``, ``page.html`` are its parts); :mod:`.heldout` embeds a
dataset's held-out images (``--data``); :mod:`.serve` serves a page on 127.0.0.1.
docs/viewer.md.
"""

from .page import build_page, material_record, write_page
from .shader import ShaderError, pyramid_mode

__all__ = ["build_page", "material_record", "write_page", "ShaderError", "pyramid_mode"]
