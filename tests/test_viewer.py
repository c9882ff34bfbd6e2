"""``neubtf view``: the page's shader against the model, in a real headless Chromium.

Debian's ``chromium`` driven by Playwright (``bash scripts/install.sh --tests``),
SwiftShader's software WebGL2. On a machine without them the browser tests are
skipped with the reason; in CI (``CI=true``) they fail instead. One browser and
one page of every material serve the module.
"""

from __future__ import annotations

import base64
import io
import json
import os
import threading
import urllib.error
import urllib.request
import zipfile

import numpy as np
import pytest

import mitsuba as mi

from helpers import random_dirs
from neubtf_mi.cli import main
from neubtf_mi.data.dataset import load_dataset, write_dataset
from neubtf_mi.model import NeuralBTF, poster_config
from neubtf_mi.model.weights import load, save
from neubtf_mi.render.viewer import build_page, pyramid_mode, shader
from neubtf_mi.render.viewer.browser import BrowserMissing, ViewerPage, headless_chromium
from neubtf_mi.render.viewer.heldout import heldout_record
from neubtf_mi.render.viewer.serve import make_server
from neubtf_mi.train.batches import texel_queries
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "scenes" / "materials").glob("*.npz"))
#: Relative RMSE of the page's B against the model's (the issue asks for 1e-3).
TOLERANCE = 1e-4
#: The poster's four configurations, and the other switches a weights file holds.
CONFIGS = {
    "neumip": dict(which=1),
    "sin": dict(which=2),
    "cat": dict(which=3),
    "sincat": dict(which=4),
    "sincat-visibility-half": dict(which=4, visibility=True, angular="half", channels=5),
    "lobe": dict(which=5, lobe_gain=4.0),
    "lobe-visibility": dict(which=5, visibility=True, parallax=False),
    "cat-xyz-flat": dict(which=3, angular="xyz", parallax=False, hidden=10),
}
SIZE = (48, 36)          # the view's canvas in the browser tests: software WebGL


def random_material(path, which, **overrides):
    """A small random-initialised model, saved to ``path``: features ten times the
    initial ones (so that the value varies with uv and lod, not only with the
    directions), decoder biased to positive values (so that most B are not 0)."""
    model = NeuralBTF.create(poster_config(which, **{"resolution": 16, "hidden": 16, "seed": 7,
                                                     **overrides}))
    for module in model.modules().values():
        module.pyramid.buffer = module.pyramid.buffer * 10.0
    *rest, (w, b) = model.decoder.layers()
    model.decoder.set_layers([*rest, (w, b + 0.5)])
    save(model, path)
    return path


@pytest.fixture(scope="module")
def material_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("viewer")
    # The shipped ones first: the page draws its first material when it opens, and
    # the view's tests use one of the same configuration (compiled once).
    files = {p.stem: p for p in SHIPPED}
    files.update({name: random_material(out / f"{name}.npz", **kw)
                  for name, kw in CONFIGS.items()})
    return files


@pytest.fixture(scope="module")
def browser():
    try:
        with headless_chromium() as b:
            yield b
    except BrowserMissing as exc:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI needs the viewer's browser: {exc}")
        pytest.skip(f"needs a browser: {exc}")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A tiny dataset (random images) for ``--data``: 12 pairs, half held out."""
    rng = np.random.default_rng(0)
    n = 12
    rgb = rng.random((n, 8, 8, 3)).astype(np.float32)
    return write_dataset(tmp_path_factory.mktemp("data") / "ds", rgb, random_dirs(n, 1),
                         random_dirs(n, 2), np.zeros(n, np.float32), meta={},
                         test_fraction=0.5)


@pytest.fixture(scope="module")
def page(browser, material_files, dataset):
    """One page of every material, with the dataset's held-out images, opened once."""
    p = ViewerPage(browser, build_page(list(material_files.values()), heldout_record(dataset),
                                       size=SIZE))
    assert p.error() is None, p.error()
    yield p
    p.close()


def queries(n, seed, levels):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-1.5, 2.5, (n, 2))
    lod = rng.uniform(-0.5, levels - 0.5, (n, 1))       # a few outside: clamped
    return np.concatenate([uv, random_dirs(n, seed), random_dirs(n, seed + 1), lod],
                          1).astype(np.float32)


def model_btf(model, q, parallax=True):
    uv = mi.Point2f(*q[:, :2].T)
    wi, wo = mi.Vector3f(*q[:, 2:5].T), mi.Vector3f(*q[:, 5:8].T)
    rho, cos_i = model.reflectance(uv, wi, wo, mi.Float(q[:, 8]), parallax=parallax)
    return np.asarray((rho * cos_i).numpy()).T


def rel_rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


# -- the page against the model ---------------------------------------------------------

#: The materials of the fast subset; the others run with the full suite (``slow``).
FAST = ("bumps", "lobe")


@pytest.mark.parametrize("name", [n if n in FAST else pytest.param(n, marks=pytest.mark.slow)
                                  for n in [p.stem for p in SHIPPED] + list(CONFIGS)])
def test_evaluate_is_the_model(page, material_files, name):
    index = list(material_files).index(name)
    model = load(material_files[name])
    q = queries(2048, seed=index, levels=model.cfg.levels)
    got = page.evaluate(q, index)
    want = model_btf(model, q)
    assert np.mean(want > 0) > 0.2                     # not a test of zeros
    assert rel_rmse(got, want) < TOLERANCE, (name, rel_rmse(got, want))


def test_parallax_material_shows_the_models_offset(page, material_files):
    index = list(material_files).index("bumps")
    model = load(material_files["bumps"])
    q = queries(1024, seed=11, levels=model.cfg.levels)
    q[:, 5:8] = random_dirs(1024, 12) * [1, 1, 0.3]      # grazing views: large shifts
    q[:, 5:8] /= np.linalg.norm(q[:, 5:8], axis=1, keepdims=True)
    got = page.lookup_uv(q, index)
    want = np.asarray(model.lookup_uv(mi.Point2f(*q[:, :2].T), mi.Vector3f(*q[:, 5:8].T),
                                      mi.Float(q[:, 8])).numpy()).T
    shift = want - (q[:, :2] - np.floor(q[:, :2]))
    texels = np.linalg.norm(shift, axis=1) * model.cfg.resolution
    assert np.median(texels) > 0.3                    # the offset is there to be seen
    assert np.abs(got - want).max() < 1e-3 / model.cfg.resolution
    # The parallax switch: the page without the offset network is the model without it.
    page.set(parallax=False)
    try:
        flat = page.evaluate(q, index)
    finally:
        page.set(parallax=True)
    want_flat = model_btf(model, q, parallax=False)
    assert rel_rmse(flat, want_flat) < TOLERANCE
    assert rel_rmse(flat, model_btf(model, q)) > 100 * TOLERANCE


def widget_point(page, light):
    """Where on the light widget a click sets ``light`` (its x, y: the disc seen from above)."""
    box = page.page.locator("#light").bounding_box()
    r = box["width"] / 2 - 6 * box["width"] / 150
    return box["x"] + box["width"] / 2 + r * light[0], box["y"] + box["height"] / 2 - r * light[1]


@pytest.mark.slow
def test_the_view_is_the_model_and_the_light_widget_moves_the_highlight(page, material_files):
    index = list(material_files).index("bumps")
    model = load(material_files["bumps"])
    page.set(material=index, shape="plane", yaw=-90, pitch=40, distance=3.0, exposure=0,
             tiling=1, lodMode="footprint", lod=0, parallax=True)
    peaks = []
    for light in ([-0.45, 0.65], [0.45, 0.65]):
        page.page.mouse.click(*widget_point(page, light))
        got_light = page.state()["light"]
        assert np.allclose(got_light[:2], light, atol=0.02), got_light
        radiance = page.capture("radiance")[..., :3]
        q, hit = page.view_queries()
        assert hit.mean() > 0.3
        want = np.zeros_like(radiance)
        want[hit] = model_btf(model, q[hit])
        assert rel_rmse(radiance[hit], want[hit]) < TOLERANCE
        lum = want.sum(-1)
        peak = np.unravel_index(np.argmax(radiance.sum(-1)), lum.shape)
        assert lum[peak] >= 0.97 * lum.max()            # the page's peak is the model's
        peaks.append(peak)
    # Light from -x, then +x: the mirror highlight of a camera looking along +y moves to +x.
    assert peaks[1][1] > peaks[0][1] + 3, peaks


def test_the_page_makes_no_request(page, browser):
    assert page.requests == []
    # The interception sees a request where a page makes one.
    leaky = ViewerPage(browser, '<img src="https://example.invalid/x.png">')
    try:
        assert any("example.invalid" in url for url in leaky.requests)
    finally:
        leaky.close()


@pytest.mark.slow
def test_without_webgl2_the_page_says_so(browser, material_files):
    no_webgl2 = """
        const real = HTMLCanvasElement.prototype.getContext;
        HTMLCanvasElement.prototype.getContext = function (kind, ...rest) {
            return kind === "webgl2" ? null : real.call(this, kind, ...rest);
        };"""
    p = ViewerPage(browser, build_page([material_files["bumps"]], size=SIZE),
                   init_script=no_webgl2)
    try:
        assert "needs WebGL2" in p.error()
        message = p.page.locator("#message")
        assert message.is_visible() and "needs WebGL2" in message.inner_text()
        with pytest.raises(Exception, match="needs WebGL2"):
            p.evaluate(np.zeros((1, 9), np.float32))
    finally:
        p.close()


@pytest.mark.slow
def test_heldout_image_beside_the_network(page, material_files, dataset):
    index = list(material_files).index("bumps")
    model = load(material_files["bumps"])
    ds = load_dataset(dataset)
    test = np.sort(ds.test_indices)
    assert page.page.locator("#data").is_visible()
    shown = set()
    for light in ([0.3, -0.2, 0.93], [-0.6, 0.5, 0.62]):
        page.set(material=index, light=light)
        state = page.state()
        yaw, pitch = np.radians(state["yaw"]), np.radians(state["pitch"])
        view = [np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)]
        light = np.asarray(light) / np.linalg.norm(light)
        d = [np.sum((ds.wi[n] - light) ** 2) + np.sum((ds.wo[n] - view) ** 2) for n in test]
        r = page.page.evaluate("() => neubtf.heldoutShown()")
        assert r["image"] == int(test[int(np.argmin(d))])
        shown.add(r["image"])
        # Beside it, the network at the image's texel centres, pair and level.
        uv, wi, wo, lod, _ = texel_queries(ds, [r["image"]])
        q = np.concatenate([uv, wi, wo, lod[:, None]], 1).astype(np.float32)
        network = np.frombuffer(base64.b64decode(r["network"]), "<f4").reshape(-1, 3)
        assert rel_rmse(network, model_btf(model, q)) < TOLERANCE
    assert len(shown) == 2


# -- the command ------------------------------------------------------------------------

def test_view_writes_a_self_contained_page(tmp_path, material_files, dataset):
    out = tmp_path / "two.html"
    assert main(["view", str(material_files["bumps"]), str(material_files["neumip"]),
                 "--data", str(dataset), "-o", str(out)]) == 0
    text = out.read_text()
    assert "http://" not in text and "https://" not in text and "<link" not in text
    data = json.loads(text.split('id="neubtf-data">')[1].split("</script>")[0])
    assert [m["name"] for m in data["materials"]] == ["bumps", "neumip"]
    assert [m["config"]["pyramid_mode"] for m in data["materials"]] == ["cat", "interp"]
    held = data["heldout"]["images"]
    assert sorted(im["index"] for im in held) == sorted(load_dataset(dataset).test_indices)
    assert not list(tmp_path.glob("*.tmp*"))


@pytest.mark.parametrize("case", ["version", "truncated", "foreign", "text", "suffix", "no-output"])
def test_bad_input_is_a_one_line_error(tmp_path, material_files, capsys, case):
    good = material_files["bumps"]
    bad = tmp_path / "bad.npz"
    out = tmp_path / "v.html"
    if case == "version":
        with zipfile.ZipFile(good) as z, zipfile.ZipFile(bad, "w") as w:
            for item in z.namelist():
                data = z.read(item)
                if item == "header.npy":
                    header = json.loads(np.load(io.BytesIO(data)).tobytes().decode())
                    header["version"] = 99
                    buf = io.BytesIO()
                    np.save(buf, np.frombuffer(json.dumps(header).encode(), np.uint8))
                    data = buf.getvalue()
                w.writestr(item, data)
    elif case == "truncated":
        bad.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    elif case == "foreign":
        np.savez(bad, x=np.zeros(3))
    elif case == "text":
        bad.write_text("not an archive")
    args = ["view", str(bad if case in ("version", "truncated", "foreign", "text") else good)]
    args += {"suffix": ["-o", str(tmp_path / "v.png")], "no-output": []}.get(case, ["-o", str(out)])
    capsys.readouterr()
    assert main(args) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("neubtf view: error: ") and "\n" not in err, err
    assert {"version": "version 99", "truncated": "bad.npz", "foreign": "header",
            "text": "not a weights file", "suffix": "HTML",
            "no-output": "--output"}[case] in err, err
    assert not out.exists() and not (tmp_path / "v.png").exists()


def test_a_material_beyond_webgl2s_limits_is_refused(tmp_path):
    path = tmp_path / "wide.npz"
    save(NeuralBTF.create(poster_config(1, resolution=8, hidden=1100)), path)
    with pytest.raises(shader.ShaderError, match="wide.npz: decoder MLP: 1100 inputs"):
        build_page([path])


def test_a_configuration_the_generator_does_not_mirror_is_refused():
    config = poster_config(4, resolution=8).to_dict()
    shader.Layout(config)
    with pytest.raises(shader.ShaderError, match=r"fields \['dropout'\] are unknown"):
        shader.Layout({**config, "dropout": 0.1})
    with pytest.raises(shader.ShaderError, match="angular inputs 'polar'"):
        shader.Layout({**config, "angular": "polar"})


def test_the_configuration_fields_are_read_by_their_names():
    assert pyramid_mode({"pyramid_mode": "interp"}) == "interp"
    assert shader.visibility_module({"visibility": True}) == "visibility"
    assert shader.visibility_module({"visibility": False}) is None


def test_serve_answers_on_loopback_only():
    server = make_server("<p>page</p>", 0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        host, port = server.server_address
        assert host == "127.0.0.1"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/") as r:
            assert r.read() == b"<p>page</p>"
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/other")
    finally:
        server.shutdown()
        server.server_close()


@pytest.mark.slow
def test_mouse_orbits_zooms_and_moves_the_light_and_lod_can_be_fixed(page, material_files):
    page.set(material=list(material_files).index("bumps"), yaw=-90, pitch=40, distance=3.0,
             light=[0.0, 0.0, 1.0], lodMode="footprint", lod=0)
    box = page.page.locator("#view").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    mouse = page.page.mouse
    mouse.move(x, y)
    mouse.down()
    mouse.move(x + 20, y + 10)
    mouse.up()
    s = page.state()
    assert s["yaw"] == pytest.approx(-98) and s["pitch"] == pytest.approx(44)
    page.page.keyboard.down("Shift")
    mouse.down()
    mouse.move(x + 20, y + 40)
    mouse.up()
    page.page.keyboard.up("Shift")
    light = page.state()["light"]
    assert np.arccos(light[2]) == pytest.approx(0.3, abs=1e-3)   # tilted by the drag
    mouse.move(x, y)
    mouse.wheel(0, 200)
    page.page.wait_for_function("() => neubtf.state.distance > 3.5", timeout=5000)
    # Footprint level: finer near the camera, coarser far away; a fixed level is that level.
    q, hit = page.view_queries()
    lod = q[..., 8][hit]
    assert lod.max() > lod.min() + 0.5
    page.set(lodMode="fixed", lod=2.5)
    try:
        q, hit = page.view_queries()
        assert np.all(q[..., 8][hit] == 2.5)
    finally:
        page.set(lodMode="footprint", lod=0)
