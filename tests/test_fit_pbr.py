"""``neubtf fit-pbr``: PBR maps fitted through stock Mitsuba BSDFs, exported as XML that
plain Mitsuba renders."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.cli import main
from neubtf_mi.data import load_dataset
from neubtf_mi.data.generate import generate
from neubtf_mi.train.pbr_fit import (BSDFS, MAPS, PBRFitError, PBRMaterial, PBROptions, fit_pbr,
                                     write_material)

ALBEDO = (0.6, 0.35, 0.15)
ALPHA = 0.2
TINT = (0.9, 0.6, 0.3)
CONDUCTOR_ALPHA = 0.25


def _flat_plastic(out, albedo):
    """A flat patch (no height) of stock roughplastic, GGX alpha 0.2: every texel the
    same BRDF up to ``albedo`` [8, 8, 3]; glossy directions per texel."""
    return generate(np.zeros(albedo.shape[:2], np.float32), albedo.astype(np.float32), out,
                    height_scale=0.0, bsdf="roughplastic", roughness=ALPHA, directions=256,
                    distribution="specular", lods=1, spp=4, progress=False, per_texel=True)


def _flat_conductor(out, tint):
    """A flat patch of the generator's conductor (roughconductor, ``material="none"``:
    a mirror scaled by the tint), GGX alpha 0.25; half of each texel's pairs near the
    mirror configuration, where its lobe is."""
    return generate(np.zeros(tint.shape[:2], np.float32), tint.astype(np.float32), out,
                    height_scale=0.0, bsdf="roughconductor", roughness=CONDUCTOR_ALPHA,
                    directions=256, distribution="specular", lods=1, spp=4, progress=False,
                    per_texel=True)


def _fit(data, tmp_path_factory, **options):
    out = tmp_path_factory.mktemp("fit") / "material"
    return out, fit_pbr(load_dataset(data), PBROptions(steps=300, batch_size=1 << 13,
                                                       **options), output=out)


@pytest.fixture(scope="module")
def uniform(tmp_path_factory):
    return _flat_plastic(tmp_path_factory.mktemp("pbr") / "flat",
                         np.broadcast_to(np.float32(ALBEDO), (8, 8, 3)))


@pytest.fixture(scope="module")
def fitted(uniform, tmp_path_factory):
    return _fit(uniform, tmp_path_factory)


@pytest.fixture(scope="module")
def fitted_conductor(tmp_path_factory):
    data = _flat_conductor(tmp_path_factory.mktemp("pbr") / "conductor",
                           np.broadcast_to(np.float32(TINT), (8, 8, 3)))
    return _fit(data, tmp_path_factory, bsdf="roughconductor")


def test_the_fit_of_a_flat_rough_plastic_recovers_alpha_and_albedo(fitted):
    out, result = fitted
    maps = result.model.numpy_maps()
    assert maps["alpha"][0] == pytest.approx(ALPHA, rel=0.05)
    albedo = maps["albedo"].reshape(-1, 3)
    np.testing.assert_allclose(albedo, np.broadcast_to(ALBEDO, albedo.shape), rtol=0.02)
    # the normals stay up, the specular at roughplastic's 1
    assert np.abs(maps["normal"].reshape(-1, 3) - [0.5, 0.5, 1.0]).max() < 0.01
    assert result.info["heldout_rel_rmse"] < 0.01
    assert json.loads((out / "fit.json").read_text())["alpha"] == pytest.approx(ALPHA, rel=0.05)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["albedo.exr", "normal.exr", "specular.exr", "material.xml", "scene.xml", "fit.json"])


def test_the_fit_of_a_flat_rough_conductor_recovers_alpha_and_tint_at_every_texel(
        fitted_conductor):
    out, result = fitted_conductor
    maps = result.model.numpy_maps()
    np.testing.assert_allclose(maps["alpha"], CONDUCTOR_ALPHA, rtol=0.05)
    tint = maps["albedo"].reshape(-1, 3)
    np.testing.assert_allclose(tint, np.broadcast_to(TINT, tint.shape), rtol=0.02)
    assert np.abs(maps["normal"].reshape(-1, 3) - [0.5, 0.5, 1.0]).max() < 0.01
    assert result.info["heldout_rel_rmse"] < 0.01
    info = json.loads((out / "fit.json").read_text())
    assert info["bsdf"] == "roughconductor" and "alpha" not in info
    assert info["alpha_median"] == pytest.approx(CONDUCTOR_ALPHA, rel=0.05)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [MAPS["albedo"], MAPS["normal"], MAPS["alpha"], "material.xml", "scene.xml",
         "fit.json"])
    assert "roughness" in MAPS["alpha"] and "alpha" in MAPS["alpha"]
    xml = (out / "material.xml").read_text()
    assert 'type="roughconductor"' in xml and 'value="none"' in xml and MAPS["alpha"] in xml


STOCK = r"""
import re
import sys
import mitsuba as mi
import numpy as np
mi.set_variant("scalar_rgb")
bsdf = mi.load_file(sys.argv[1] + "/material.xml")
scene = mi.load_file(sys.argv[1] + "/scene.xml", spp=4, res=24)
image = np.array(mi.render(scene))
assert "neubtf_mi" not in sys.modules
plugins = ",".join(re.findall(r"^\s*(?:nested_bsdf = )?(\w+)\[", str(bsdf), re.M)[:2])
print(plugins, float(image.mean()), bool(np.isfinite(image).all()))
"""


@pytest.mark.parametrize("which", ["fitted", "fitted_conductor"])
def test_the_exported_xml_renders_in_a_process_without_neubtf_mi(which, request):
    out, result = request.getfixturevalue(which)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-c", STOCK, str(out)], capture_output=True,
                          text=True, env=env, cwd=str(out.parent), timeout=300)
    assert done.returncode == 0, done.stderr
    plugins, mean, finite = done.stdout.split()
    assert finite == "True" and float(mean) > 0.01, done.stdout
    assert plugins.lower() == "normalmap," + result.model.kind, done.stdout


def test_the_exported_maps_are_the_fitted_material(tmp_path):
    """A two-colour patch: the file's material (EXR maps by relative path) evaluates
    as the fitted one, texel by texel, and each half keeps its own albedo (so neither
    the maps nor the data are flipped)."""
    albedo = np.empty((8, 8, 3), np.float32)
    albedo[:4] = (0.7, 0.2, 0.1)         # rows 0-3: v < 0.5
    albedo[4:] = (0.1, 0.3, 0.6)
    data = _flat_plastic(tmp_path / "two", albedo)
    out = tmp_path / "fit"
    result = fit_pbr(load_dataset(data), PBROptions(steps=200, batch_size=1 << 13), output=out)
    got = result.model.numpy_maps()["albedo"].reshape(8, 8, 3)
    np.testing.assert_allclose(got, albedo, rtol=0.03, atol=0.005)
    rng = np.random.default_rng(0)
    n = 256
    uv = mi.Point2f(*rng.random((n, 2)).T.astype(np.float32))
    light = mi.Vector3f(*np.float32([0.3, 0.2, 0.93]).repeat(n).reshape(3, n))
    view = mi.Vector3f(*np.float32([-0.28, -0.2, 0.94]).repeat(n).reshape(3, n))
    ours = np.array(result.model.eval(uv, light, view))
    np.testing.assert_allclose(_stock_eval(out, uv, light, view), ours, rtol=1e-4, atol=1e-6)


def _stock_eval(out, uv, light, view) -> np.ndarray:
    """``out/material.xml`` loaded by Mitsuba, evaluated as :meth:`PBRMaterial.eval`."""
    stock = mi.load_file(str(out / "material.xml"))
    si = dr.zeros(mi.SurfaceInteraction3f, dr.width(uv))
    si.uv, si.wi = uv, view
    si.n = mi.Normal3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0), mi.Normal3f(0, 0, 1))
    si.dp_du, si.dp_dv = mi.Vector3f(1, 0, 0), mi.Vector3f(0, 1, 0)
    return np.array(stock.eval(mi.BSDFContext(), si, light))


def _hemisphere(rng, n, zmin=0.2):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + zmin
    return mi.Vector3f(*(v / np.linalg.norm(v, axis=1, keepdims=True)).T.astype(np.float32))


@pytest.mark.parametrize("bsdf", BSDFS)
def test_an_exported_material_evaluates_as_the_material_it_came_from(bsdf, tmp_path):
    """Random raw values on 6 x 8 texels (every map varies from texel to texel): the
    written files (material.xml, the EXR maps) evaluate as the material itself, at
    random uv and directions (a map flipped, transposed or not exported fails)."""
    material = PBRMaterial(bsdf, (6, 8))
    rng = np.random.default_rng(1)
    for key, value in material.values.items():
        raw = np.asarray(value)
        material.values[key] = mi.Float((raw + rng.normal(0, 0.3, raw.shape)).astype(np.float32))
    with dr.suspend_grad():
        material.write(material.values)
    write_material(material, tmp_path / "m")
    n = 1024
    uv = mi.Point2f(*rng.random((n, 2)).T.astype(np.float32))
    light, view = _hemisphere(rng, n), _hemisphere(rng, n)
    ours = np.array(material.eval(uv, light, view))
    assert ours.std() > 0.01
    np.testing.assert_allclose(_stock_eval(tmp_path / "m", uv, light, view), ours,
                               rtol=1e-4, atol=1e-6)


def test_cli_principled_writes_a_roughness_map_and_refuses_to_clobber(uniform, tmp_path, capsys):
    out = tmp_path / "principled"
    assert main(["fit-pbr", str(uniform), "-o", str(out), "--bsdf", "principled", "--steps",
                 "20", "--no-progress"]) == 0
    assert "principled maps fitted" in capsys.readouterr().out
    assert (out / MAPS["roughness"]).is_file() and "roughness" in MAPS["roughness"]
    assert not (out / MAPS["specular"]).exists()
    xml = (out / "material.xml").read_text()
    assert 'type="principled"' in xml and MAPS["roughness"] in xml
    assert mi.load_file(str(out / "scene.xml")) is not None
    assert main(["fit-pbr", str(uniform), "-o", str(out), "--steps", "20",
                 "--no-progress"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "already exists" in err
    assert main(["fit-pbr", str(uniform), "-o", str(tmp_path / "x"), "--loss", "nope",
                 "--no-progress"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "loss" in err
    with pytest.raises(PBRFitError, match="bsdf"):
        PBROptions(bsdf="diffuse")


def test_cli_roughconductor_prints_the_median_alpha_and_refuses_an_unknown_bsdf(
        uniform, tmp_path, capsys):
    out = tmp_path / "conductor"
    assert main(["fit-pbr", str(uniform), "-o", str(out), "--bsdf", "roughconductor",
                 "--steps", "20", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "roughconductor maps fitted" in printed and "median GGX alpha" in printed
    assert (out / MAPS["alpha"]).is_file() and not (out / MAPS["specular"]).exists()
    with pytest.raises(SystemExit) as exit_:
        main(["fit-pbr", str(uniform), "-o", str(tmp_path / "x"), "--bsdf", "bogus"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and "argument --bsdf: invalid choice: 'bogus'" in errors[0]
    assert "roughconductor" in errors[0] and "Traceback" not in err
    assert not (tmp_path / "x").exists()
    with pytest.raises(PBRFitError, match="bsdf='bogus'.*roughconductor"):
        PBROptions(bsdf="bogus")


def test_one_thread_writes_and_reads_the_maps(uniform, tmp_path):
    """``neubtf --threads 1 fit-pbr``: mi.Bitmap's file I/O waits on Dr.Jit's pool,
    which a pool of one deadlocks; the maps are written (and read) with two."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    code = ("import sys; from neubtf_mi.cli import main; sys.exit(main(sys.argv[1:]))")
    done = subprocess.run([sys.executable, "-c", code, "--threads", "1", "fit-pbr", str(uniform),
                           "-o", str(tmp_path / "one"), "--steps", "5", "--no-progress"],
                          capture_output=True, text=True, timeout=240,
                          env={**os.environ, "PYTHONPATH": root})
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "one" / "albedo.exr").is_file()
