"""``neubtf render`` / ``info`` / ``bench`` end to end on the shipped material."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.cli import main
from neubtf_mi.evaluate.render_bench import bench_render, load_scene
from neubtf_mi.render.driver import render, write_image

ROOT = Path(__file__).resolve().parents[1]
PREVIEW = ROOT / "scenes" / "preview.xml"


def test_render_writes_png_and_exr(tmp_path, capsys):
    out = tmp_path / "prev"
    assert main(["render", str(PREVIEW), "-o", str(out), "--spp", "2", "-D", "res=24"]) == 0
    png, exr = mi.Bitmap(str(out) + ".png"), mi.Bitmap(str(out) + ".exr")
    assert list(png.size()) == list(exr.size()) == [24, 24]
    img = np.array(exr)
    assert np.all(np.isfinite(img)) and img.mean() > 0.01
    assert "rendered" in capsys.readouterr().out


@pytest.mark.slow
def test_wavefront_passes_and_symbolic_agree():
    scene = mi.load_file(str(PREVIEW), res="16")
    a, _ = render(scene, spp=64, mode="wavefront", max_paths=16 * 16 * 8)   # 8 passes
    b, _ = render(scene, spp=64, mode="symbolic")
    a, b = np.array(a), np.array(b)
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    # independent estimates of the same image: means agree within MC noise
    assert abs(a.mean() - b.mean()) < 0.05 * b.mean()


@pytest.mark.parametrize("integrator",
                         [pytest.param("path", marks=pytest.mark.slow), "neubtf_path"])
def test_repeated_renders_keep_the_scenes_spp(integrator):
    # Mitsuba's C++ integrators overwrite the sensor's sample count with the spp
    # of each pass: render(scene) must still render the scene's spp every time.
    xml = PREVIEW.read_text().replace('<integrator type="neubtf_path">',
                                      f'<integrator type="{integrator}">')
    from neubtf_mi.render.xml import load_string, resolving_from
    with resolving_from(PREVIEW.parent):
        scene = load_string(xml, res="16", spp="8")
    first = np.array(render(scene, max_paths=16 * 16 * 2)[0])       # 4 passes of 2 spp
    assert scene.sensors()[0].sampler().sample_count() == 8
    second = np.array(render(scene, max_paths=16 * 16 * 2)[0])
    np.testing.assert_allclose(first, second, rtol=1e-5, atol=1e-6)   # 16 spp, not 2


@pytest.mark.slow
def test_render_notes_what_a_stock_integrator_gives_the_environment(tmp_path, capsys):
    """The preview (a constant environment beside a sun) under stock ``path`` gets a note
    naming the share and the two remedies; under ``neubtf_path``, or with the
    environment's ``sampling_weight`` 0, it gets none."""
    material = PREVIEW.parent / "materials" / "bumps.npz"
    xml = PREVIEW.read_text().replace('value="materials/bumps.npz"', f'value="{material}"')
    variants = {
        "path": xml.replace('<integrator type="neubtf_path">', '<integrator type="path">'),
        "neubtf_path": xml,
        "weight0": xml.replace('<integrator type="neubtf_path">', '<integrator type="path">')
                      .replace('<emitter type="constant">', '<emitter type="constant">\n'
                               '        <float name="sampling_weight" value="0"/>'),
    }
    assert str(material) in xml and variants["path"] != xml
    assert "sampling_weight" in variants["weight0"]
    notes = {}
    for name, text in variants.items():
        scene = tmp_path / f"{name}.xml"
        scene.write_text(text)
        assert main(["render", str(scene), "-o", str(tmp_path / name), "--spp", "1",
                     "-D", "res=8"]) == 0
        notes[name] = capsys.readouterr().err
    assert "PathIntegrator gives 50% of its emitter samples" in notes["path"]
    assert "neubtf_path" in notes["path"] and "sampling_weight" in notes["path"]
    assert notes["neubtf_path"] == "" and notes["weight0"] == ""


def test_bad_render_input_is_named(tmp_path, capsys):
    assert main(["render", str(tmp_path / "none.xml")]) == 1
    assert "none.xml" in capsys.readouterr().err
    assert main(["render", str(PREVIEW), "--spp", "0"]) == 1
    assert "--spp" in capsys.readouterr().err


def test_info_describes_the_shipped_material(capsys):
    assert main(["info", str(ROOT / "scenes/materials/bumps.npz"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["config"]["pyramid_mode"] in ("cat", "interp") and d["mb"] > 0


def test_diffuse_substitute_scene_has_no_neural_bsdf():
    scene = load_scene(PREVIEW, diffuse=True, res="8")
    assert all(type(s.bsdf()).__name__ != "NeuBTF" for s in scene.shapes())
    assert any(type(s.bsdf()).__name__ == "NeuBTF"
               for s in load_scene(PREVIEW, res="8").shapes())


@pytest.mark.slow
def test_bench_reports_ratios():
    r = bench_render(PREVIEW, spp=1, repeats=1, modes=("wavefront",), res="8")
    m = r["modes"]["wavefront"]
    assert m["queries"] > 0 and m["neubtf_over_diffuse"] > 0


def test_bench_sets_the_scenes_parameters(tmp_path, capsys):
    """``neubtf bench SCENE -D material=...``: the material reaches the scene (a missing
    one is named by the plugin), the parameters are recorded; the image size is given
    once, and -D has no scene to go to with --materials."""
    out = tmp_path / "b.json"
    bricks = str(ROOT / "scenes" / "materials" / "bricks.npz")
    assert main(["bench", str(PREVIEW), "-D", f"material={bricks}", "--res", "8", "--spp",
                 "1", "--repeats", "1", "--modes", "wavefront", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["params"] == {"material": bricks, "res": "8"}
    capsys.readouterr()
    assert main(["bench", str(PREVIEW), "-D", f"material={tmp_path / 'none.npz'}", "--res",
                 "8", "--spp", "1", "--repeats", "1", "--modes", "wavefront"]) == 1
    assert "none.npz" in capsys.readouterr().err
    assert main(["bench", str(PREVIEW), "-D", "res=8", "--res", "16"]) == 1
    assert "give the image size once" in capsys.readouterr().err
    assert main(["bench", "--materials", bricks, "-D", "res=8"]) == 1
    assert "--materials" in capsys.readouterr().err


def test_help_runs_without_a_variant():
    out = subprocess.run([sys.executable, "-m", "neubtf_mi.cli", "--help"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0 and "render" in out.stdout and "train" in out.stdout


def test_help_imports_no_command_module():
    # A command's module is imported only for that command (cli.COMMANDS).
    code = ("import sys\nfrom neubtf_mi import cli\n"
            "try:\n    cli.main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "print([m for _, m, _ in cli.COMMANDS if m in sys.modules])")
    def imported(*argv):
        out = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True,
                             text=True, timeout=120, cwd=ROOT)
        assert out.returncode == 0, out.stderr
        return out.stdout.splitlines()[-1], out.stdout
    modules, _ = imported("--help")
    assert modules == "[]"
    modules, text = imported("--threads", "1", "train", "--help")
    # train's parser shares the sampler options of train-sampler (train --sampler)
    assert set(ast.literal_eval(modules)) == {"neubtf_mi.cli.train",
                                              "neubtf_mi.cli.train_sampler"}
    assert "--steps" in text
