"""A viewer page in a headless Chromium, driven by Playwright (tests, benchmarks,
users' own checks).

The browser is the system's ``chromium`` (Debian's package; ``bash
scripts/install.sh --tests``), never one Playwright downloads, with SwiftShader's
software WebGL2 so that the page runs the same on a machine without a GPU.
Playwright is the optional ``browser`` extra; this module imports it only when
a browser is started.
"""

from __future__ import annotations

import base64
import contextlib
import shutil

import numpy as np

#: Chromium's flags: no sandbox (containers, root), ANGLE on SwiftShader (software WebGL2).
CHROMIUM_ARGS = ("--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader")


class BrowserMissing(RuntimeError):
    """No chromium, or no Playwright, on this machine."""


def find_chromium() -> str:
    """The system chromium's path; :class:`BrowserMissing` (saying what to install) if none."""
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    raise BrowserMissing("no chromium on PATH (Debian: apt-get install chromium, or "
                         "bash scripts/install.sh --tests)")


@contextlib.contextmanager
def headless_chromium():
    """A started headless Chromium (a Playwright ``Browser``), closed on exit."""
    executable = find_chromium()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise BrowserMissing("Playwright is not installed (pip install -e '.[browser]', or "
                             "bash scripts/install.sh --tests)") from None
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=executable, args=list(CHROMIUM_ARGS))
        try:
            yield browser
        finally:
            browser.close()


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a, "<f4").tobytes()).decode("ascii")


def _floats(s: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(s), "<f4").copy()


class ViewerPage:
    """A viewer page opened in ``browser`` from its HTML (no URL: nothing to fetch).

    Every request the page makes is refused and recorded in :attr:`requests`.
    """

    def __init__(self, browser, html: str, viewport=(1000, 700), init_script: str | None = None):
        self.page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
        self.requests: list[str] = []
        self.errors: list[str] = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.route("**/*", lambda route: route.abort())
        if init_script:           # runs before the page's own scripts
            self.page.evaluate("() => { " + init_script + " }")
        self.page.set_content(html, wait_until="load")

    def error(self) -> str | None:
        """The page's error message (``window.neubtf.error``), None when it runs."""
        return self.page.evaluate("() => window.neubtf ? window.neubtf.error : 'no neubtf'")

    def evaluate(self, queries: np.ndarray, material: int = 0) -> np.ndarray:
        """``window.neubtf.evaluate``: ``[n, 9]`` queries -> ``[n, 3]`` BTF values."""
        s = self.page.evaluate(
            "async ([q, i]) => neubtf.toBase64(await neubtf.evaluate(neubtf.fromBase64(q), i))",
            [_b64(queries), material])
        return _floats(s).reshape(-1, 3)

    def lookup_uv(self, queries: np.ndarray, material: int = 0) -> np.ndarray:
        """``window.neubtf.lookupUV``: ``[n, 9]`` queries -> ``[n, 2]`` decoder lookup uv."""
        s = self.page.evaluate(
            "async ([q, i]) => neubtf.toBase64(await neubtf.lookupUV(neubtf.fromBase64(q), i))",
            [_b64(queries), material])
        return _floats(s).reshape(-1, 2)

    def capture(self, kind: str) -> np.ndarray:
        """One of the view's float images, ``[height, width, 4]``, top row first."""
        r = self.page.evaluate(
            "async (k) => { const c = await neubtf.capture(k);"
            " return [c.width, c.height, neubtf.toBase64(c.data)]; }", kind)
        return _floats(r[2]).reshape(r[1], r[0], 4)

    def view_queries(self) -> tuple[np.ndarray, np.ndarray]:
        """The current view's per-pixel queries ``[h, w, 9]`` and its hit mask ``[h, w]``."""
        a, light, view = (self.capture(k) for k in ("query", "light", "view"))
        q = np.concatenate([a[..., :2], light[..., :3], view[..., :3], a[..., 2:3]], -1)
        return q, a[..., 3] > 0.5

    def set(self, **state) -> float:
        """Change the view's state (``window.neubtf.state`` keys) and draw; the frame's ms."""
        return self.page.evaluate("(s) => neubtf.set(s)", state)

    def state(self) -> dict:
        return self.page.evaluate("() => JSON.parse(JSON.stringify(neubtf.state))")

    def close(self) -> None:
        self.page.close()
