"""``<bsdf type="neubtf" weights="m.npz">``: neubtf_mi.load_file / load_string."""

from pathlib import Path

import mitsuba as mi
import numpy as np
import pytest

import neubtf_mi
from neubtf_mi.render.driver import render
from neubtf_mi.render.xml import add_to_neubtf, rewrite

ROOT = Path(__file__).resolve().parents[1]
BUMPS = ROOT / "scenes" / "materials" / "bumps.npz"

SCENE = """<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="2"/></integrator>
    <sensor type="perspective">
        <transform name="to_world"><lookat origin="0,0,3" target="0,0,0" up="0,1,0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="4"/></sampler>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film>
    </sensor>
    <shape type="rectangle">{bsdf}</shape>
    <emitter type="constant"/>
</scene>"""


def test_rewrite_touches_only_neubtf_weights():
    assert rewrite('<bsdf type="neubtf" weights="a.npz"/>') == \
        '<bsdf type="neubtf"><string name="weights" value="a.npz"/></bsdf>'
    assert rewrite("<bsdf id='x' weights='a&amp;b.npz' type='neubtf'>") == \
        "<bsdf id='x' type='neubtf'><string name=\"weights\" value='a&amp;b.npz'/>"
    other = '<bsdf type="diffuse" weights="a.npz"/>'
    assert rewrite(other) == other


def test_add_to_neubtf_switches_every_neubtf_only():
    xml = ('<bsdf type="neubtf" id="a"><string name="weights" value="x"/></bsdf>'
           '<bsdf type="diffuse"/><bsdf id="b" type="neubtf" weights="y"/>')
    out = add_to_neubtf(xml, "<C/>")
    assert out.count("<C/>") == 2 and '<bsdf type="diffuse"/>' in out
    assert out.index("<C/>") < out.index('value="x"')


def _bsdf_of(scene):
    return scene.shapes()[0].bsdf()


def test_weights_attribute_round_trip_renders(tmp_path):
    xml = SCENE.format(bsdf=f'<bsdf type="neubtf" weights="{BUMPS.name}"/>')
    path = tmp_path / "scene.xml"
    path.write_text(xml)
    (tmp_path / BUMPS.name).write_bytes(BUMPS.read_bytes())   # relative to the scene file
    with pytest.raises(Exception, match="weights"):
        mi.load_file(str(path))                                # Mitsuba's own parser refuses it
    scene = neubtf_mi.load_file(path)
    assert _bsdf_of(scene).weights_path == (tmp_path / BUMPS.name).resolve()
    image = np.array(render(scene, spp=4)[0])
    # same material through the <string> child: the same image (same seed)
    child = SCENE.format(bsdf=f'<bsdf type="neubtf"><string name="weights" value="{BUMPS}"/></bsdf>')
    ref = np.array(render(mi.load_string(child), spp=4)[0])
    assert np.all(np.isfinite(image)) and image.mean() > 0.01
    np.testing.assert_allclose(image, ref, rtol=1e-5, atol=1e-6)


def test_load_string_and_parameters():
    xml = SCENE.format(bsdf='<bsdf type="neubtf" weights="$m"/>').replace(
        "<scene version=\"3.0.0\">", "<scene version=\"3.0.0\"><default name=\"m\" value=\"x\"/>")
    scene = neubtf_mi.load_string(xml, m=str(BUMPS))
    assert _bsdf_of(scene).weights_path == BUMPS.resolve()


def test_other_unknown_attributes_still_fail():
    xml = SCENE.format(bsdf=f'<bsdf type="neubtf" weights="{BUMPS}" colour="red"/>')
    with pytest.raises(Exception, match="colour"):
        neubtf_mi.load_string(xml)


def test_neubtf_materials_are_loaded_on_the_calling_thread(monkeypatch):
    """Mitsuba's parallel loading would run the constructors on its worker threads
    (render/xml.py, ``_serial``: CPython 3.11's ast fails there now and then); the
    preview's three materials, loaded three times, all on this thread."""
    import threading

    from neubtf_mi.render.bsdf import NeuBTF
    threads = []
    real = NeuBTF.__init__

    def init(self, props):
        threads.append(threading.get_ident())
        real(self, props)
    monkeypatch.setattr(NeuBTF, "__init__", init)
    for _ in range(3):
        neubtf_mi.load_file(ROOT / "scenes" / "preview.xml")
    assert len(threads) >= 6 and set(threads) == {threading.get_ident()}
