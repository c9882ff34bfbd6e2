"""``neubtf validate``: the path-traced reference is the dataset's micro-geometry.

Two independent checks that the reference is right:
* a flat height field's micro-geometry mesh renders like a plainly textured plane
  (same seeds, so equal up to float rounding), and a shifted or transposed albedo
  does not;
* the reference seen straight down, one pixel per texel, reproduces the generator's
  own BTF image of that (wi, wo) pair (a different renderer: the generator's
  periodic ray marcher), and a one-texel shift of it does not.
Then the CLI on a tiny trained material, and the refusals.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import neubtf_mi

neubtf_mi.set_variant()

from helpers import edit_meta  # noqa: E402
from neubtf_mi.cli import main as neubtf  # noqa: E402
from neubtf_mi.data.generate import Effects, PatchRenderer, generate  # noqa: E402
from neubtf_mi.data.geometry import MicroGeometry  # noqa: E402
from neubtf_mi.data.presets import PRESETS  # noqa: E402
from neubtf_mi.evaluate.validate import (Setup, compare, direction, reference_scene, render_image, textured_scene)

RES = 16


def _dataset(path, height, albedo, **kw):
    opts = dict(height_scale=0.08, bsdf="roughplastic", roughness=0.3, directions=2, lods=1,
                spp=1, progress=False, interreflections=1)
    return MicroGeometry.from_dataset(generate(height, albedo, path, **{**opts, **kw}))


@pytest.fixture(scope="module")
def flat(tmp_path_factory):
    rng = np.random.default_rng(2)
    albedo = rng.uniform(0.1, 0.9, (RES, RES, 3)).astype(np.float32)
    return _dataset(tmp_path_factory.mktemp("flat") / "flat", np.full((RES, RES), 0.3), albedo)


SMALL = Setup(view=(35, 20), light=(50, 250), tiles=2, resolution=64, downsample=2, spp=4)


def _flat_vs_textured(geometry, albedo, setup=SMALL):
    ref = render_image(reference_scene(geometry, setup, 1), setup, 5, "symbolic")
    tex = render_image(textured_scene(albedo, geometry.record["base_bsdf"], setup, 1),
                       setup, 5, "symbolic")
    return compare(tex, ref, setup), ref, tex


def test_flat_micro_geometry_equals_the_textured_plane(flat):
    p, ref, tex = _flat_vs_textured(flat, flat.albedo)
    assert ref.mean() > 0.02                     # lit, not a black-on-black match
    # Same rays, same samples: only float rounding of the hit points differs (a
    # sample landing on the other side of a texel border now and then).
    assert p["psnr_linear"] > 60, p
    assert np.mean(np.abs(ref - tex) > 1e-5) < 0.01


@pytest.mark.parametrize("change", [
    lambda a: np.roll(a, 1, axis=1),             # shifted one texel along u
    lambda a: np.roll(a, 1, axis=0),             # ... along v
    lambda a: np.ascontiguousarray(a.transpose(1, 0, 2)),   # u and v swapped
    lambda a: np.ascontiguousarray(a[::-1]),     # v flipped
])
def test_a_wrong_albedo_fails_the_comparison(flat, change):
    p, _, _ = _flat_vs_textured(flat, change(flat.albedo))
    assert p["psnr_linear"] < 40, p


@pytest.mark.slow
def test_reference_reproduces_the_generators_btf_image(tmp_path):
    height, albedo = PRESETS["bumps"](RES, seed=1)
    g = _dataset(tmp_path / "bumps", height, albedo, height_scale=0.1)
    wi = direction(40, 200)
    spp = 256
    # Three tiles (so shadows and bounces see neighbours, as the generator's periodic
    # marcher does), the camera on the middle one: one pixel per texel, from above.
    setup = Setup(view=(0, 0), light=(40, 200), tiles=3, coverage=1 / 3, resolution=RES,
                  downsample=1, spp=spp, border=0)
    ref = render_image(reference_scene(g, setup, 1), setup, 3, "symbolic")
    renderer = PatchRenderer(g.height, g.albedo, height_scale=0.1, bsdf="roughplastic",
                             roughness=0.3)
    btf = renderer.render(wi[None], np.float32([[0, 0, 1]]), [0], spp, 11,
                          Effects(True, True, 1, False))[0, 0]
    btf = btf[::-1]                              # dataset row 0 = v = 0; image row 0 = top
    p = compare(ref, btf, setup)
    # Measured: 50.4 dB, while two generator runs of 256 spp agree to 52.6 dB: the
    # difference is Monte Carlo noise. Shifted one texel: 25 dB; v flipped: 34 dB.
    assert p["psnr_linear"] > 45, p
    assert compare(ref, np.roll(btf, 1, axis=1), setup)["psnr_linear"] < p["psnr_linear"] - 10
    assert compare(ref, btf[::-1], setup)["psnr_linear"] < p["psnr_linear"] - 10


@pytest.mark.slow
def test_the_oracle_scores_what_a_perfect_fit_of_the_data_would(tmp_path):
    """The oracle plane (the generator's BTF of the render's one pair) matches the
    micro-geometry in the mean (without the 1 / cos(theta_i) of its reflectance the
    ratio would be cos 60 = 0.5) and up to what texel-sized data can show; the BTF
    of another light azimuth does not."""
    from neubtf_mi.evaluate.oracle import oracle_btf, oracle_scene
    from neubtf_mi.evaluate.validate import reference_images
    height, albedo = PRESETS["bumps"](RES, seed=1)
    g = _dataset(tmp_path / "bumps", height, albedo, height_scale=0.1)
    setup = Setup(view=(35, 20), light=(60, 250), tiles=3, resolution=48, downsample=4,
                  spp=64)
    refs = reference_images(g, setup, 1)
    floor = compare(refs["reference_seed2"], refs["reference"], setup)

    def score(btf):
        return compare(render_image(oracle_scene(btf, setup), setup, 5, "symbolic"),
                       refs["reference"], setup)
    good = score(oracle_btf(g, setup))
    # Measured: ratio 1.003, 0.069 against a noise floor of 0.029 (16^2 texels, about
    # one per pixel: the texel lookup's share); another azimuth 0.45.
    assert abs(good["ratio"] - 1) < 0.02, good
    assert floor["rel_rmse"] < good["rel_rmse"] < 0.1, (good, floor)
    other = oracle_btf(g, Setup(**{**setup.__dict__, "light": (60, 70)}))
    assert score(other)["rel_rmse"] > 4 * good["rel_rmse"]


def _model_mean(model, u, v, light_phi):
    """The model's value averaged over texel positions (u, v), light at 50 deg, seen
    from straight above (no parallax then)."""
    from neubtf_mi.train.heldout import predict
    uv = np.stack([np.ravel(u) % 1, np.ravel(v) % 1], 1)
    n = len(uv)
    return predict(model, uv, np.tile(direction(50, light_phi), (n, 1)),
                   np.tile([0.0, 0.0, 1.0], (n, 1)), np.zeros(n))


@pytest.mark.slow
def test_neural_surface_is_the_model_at_its_uv_and_light(small_model, tmp_path):
    """The neural plane (and sphere) query the model at the right uv and in the right
    local frame: an azimuth error of the light or a texel shift shows."""
    from neubtf_mi.model import weights
    from neubtf_mi.evaluate.validate import neural_scene
    path = weights.save(small_model, tmp_path / "m.npz")
    res = small_model.cfg.resolution
    setup = Setup(view=(0, 0), light=(50, 200), tiles=3, coverage=1 / 3, resolution=res,
                  downsample=1, spp=64, border=0)
    img = render_image(neural_scene(path, setup, 1, (res, res)), setup, 0, "wavefront")
    k = 8                                        # 8 x 8 sub-texel points per pixel
    t = (np.arange(res * k) + 0.5) / (res * k)
    U, V = np.meshgrid(t, t)

    def expected(phi, shift=0):
        e = _model_mean(small_model, U + shift / res, V, phi).reshape(res, k, res, k, 3)
        return e.mean((1, 3))[::-1]              # image row 0 = top = v near 1
    from neubtf_mi.metrics import psnr_pair
    good = psnr_pair(img, expected(200))["psnr_linear"]
    assert good > 80                              # measured 92.7 dB
    assert psnr_pair(img, expected(290))["psnr_linear"] < good - 30    # light 90 deg off
    assert psnr_pair(img, expected(200, 1))["psnr_linear"] < good - 15  # one texel off

    # Sphere, seen on the equator: the image centre is longitude 0 / latitude 0, the
    # local frame there is the world's (east = +x = u, north = +y = v).
    sp = Setup(view=(0, 0), light=(50, 200), tiles=8, resolution=64, downsample=1, spp=64,
               sphere=True)
    centre = render_image(neural_scene(path, sp, 1, (res, res)), sp, 0,
                          "wavefront")[31:33, 31:33].mean((0, 1))
    from neubtf_mi.evaluate.validate import SPHERE_HALF_VIEW
    half = SPHERE_HALF_VIEW * 2 / 64 / (np.pi / 8)      # one pixel in patch units
    s = np.linspace(-1, 1, 9) * half
    Us, Vs = np.meshgrid(s, s)

    def rel(phi):
        e = _model_mean(small_model, Us, Vs, phi).mean(0)
        return np.abs(centre - e).max() / e.max()
    assert rel(200) < 0.01                        # measured 0.2 %
    assert rel(290) > 0.04 and rel(20) > 0.04     # measured 6 % and 17 %


# ----------------------------------------------------------------------------- CLI

@pytest.fixture(scope="module")
def material(tmp_path_factory):
    from neubtf_mi.train.trainer import train
    root = tmp_path_factory.mktemp("cli")
    data = root / "bumps"
    assert neubtf(["generate", "--preset", "bumps", "--resolution", "16", "--directions", "16",
                   "--lods", "1", "--spp", "1", "--no-progress", "--out", str(data)]) == 0
    weights = root / "bumps.npz"
    train(data, 4, steps=20, output=weights, batch_size=1024)
    return data, weights


@pytest.mark.slow
def test_cli_validate_writes_the_image_and_reports(material, tmp_path, capsys):
    data, weights = material
    out = tmp_path / "cmp.png"
    args = ["validate", str(weights), str(data), "--resolution", "32", "--downsample", "2",
            "--spp", "2", "--tiles", "2", "--view", "45,30", "--no-progress"]
    assert neubtf(args + ["--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert out.stat().st_size > 5000 and report["image"] == str(out)
    assert report["setup"]["view"] == [45.0, 30.0] and report["bounces"] == 1
    for key in ("neural", "textured", "oracle", "noise_floor"):
        assert np.isfinite(report[key]["psnr_linear"]) and np.isfinite(report[key]["psnr_srgb"])
    assert report["noise_floor"]["psnr_linear"] > report["textured"]["psnr_linear"]
    from neubtf_mi.evaluate.validate import flip_available
    assert [n for n in report["notes"] if "FLIP" not in n] == []
    assert ("flip" in report["neural"]) == flip_available()
    assert report["noise_floor"]["rel_rmse"] < report["textured"]["rel_rmse"]
    # The scale-free numbers: the mean ratio of two seeds of one render is ~1, the
    # per-pixel error (no box filter) is above the filtered one.
    for key in ("neural", "textured", "noise_floor"):
        r = report[key]
        assert r["rel_rmse_pixel"] > r["rel_rmse"] > 0 and r["ratio"] > 0, key
    assert abs(report["noise_floor"]["ratio"] - 1) < 0.2
    assert neubtf(args + ["--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "mean ratio" in printed and "per pixel" in printed and "oracle (the data)" in printed
    assert neubtf(args + ["--out", str(tmp_path / "s.png"), "--sphere", "--tiles", "1",
                          "--json"]) == 0
    sphere = json.loads(capsys.readouterr().out)
    assert sphere["setup"]["sphere"] and (tmp_path / "s.png").is_file()
    assert "oracle" not in sphere                # no one pair on a sphere
    # The displaced sphere faces outwards (a mesh wound inwards would render black).
    assert sphere["mean"]["reference"] > 0.5 * sphere["mean"]["textured"] > 0



def test_cli_validate_refuses_data_without_geometry(material, tmp_path, capsys):
    data, weights = material
    old = tmp_path / "old"
    shutil.copytree(data, old)
    edit_meta(old, lambda m: m.pop("geometry"))
    assert neubtf(["validate", str(weights), str(old), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "meta.json" in err and 'no "geometry" record' in err
    edit_meta(old, lambda m: (m.pop("producer"), m.update(source="UBO2014", file="x.btf")))
    assert neubtf(["validate", str(weights), str(old), "--no-progress"]) == 1
    assert "no micro-geometry to compare with" in capsys.readouterr().err
    assert neubtf(["validate", str(weights), str(data), "--view", "95,0",
                   "--no-progress"]) == 1
    assert "--view" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.png"))


def test_validate_notes_a_dataset_other_than_the_training_one(material, tmp_path):
    from neubtf_mi.evaluate.validate import validate
    data, weights = material
    other = tmp_path / "other"
    shutil.copytree(data, other)
    edit_meta(other, lambda m: m["producer"].update(seed=99))
    r = validate(weights, other, Setup(resolution=16, downsample=1, spp=1, tiles=1),
                 progress=False)
    assert any("trained on dataset 'bumps'" in n and "producer" in n for n in r["notes"])


def test_flip_is_called_on_the_filtered_images_reference_first(monkeypatch):
    # flip-evaluator is an optional extra (not installed here): a stand-in with
    # its signature, evaluate(reference, test, "HDR") -> (error map, mean, params),
    # returning the signed difference, so that swapped images change the sign.
    import sys
    import types

    from neubtf_mi.evaluate import validate as val
    calls = []

    def evaluate(reference, test, mode, applyMagma=True):
        calls.append((reference.shape, test.shape, mode, applyMagma, reference.dtype))
        return (test - reference)[..., :1], None, {}
    monkeypatch.setitem(sys.modules, "flip_evaluator", types.SimpleNamespace(evaluate=evaluate))
    assert val.flip_available()
    setup = Setup(resolution=32, downsample=2, spp=1, tiles=1, border=0.25)
    rng = np.random.default_rng(0)
    a, b = rng.random((32, 32, 3)), rng.random((32, 32, 3)) + 0.5
    a[:8] += 2.0                                   # outside the mask: must not count
    out = compare(a, b, setup)
    assert calls == [((16, 16, 3), (16, 16, 3), "HDR", False, np.float32)]
    mask = val.comparison_mask(setup)
    assert 0 < mask.sum() < mask.size
    want = (val.box_downsample(a, 2) - val.box_downsample(b, 2))[..., 0][mask].mean()
    assert want < -0.2 and out["flip"] == pytest.approx(want, abs=1e-5)
    # Without the package: no "flip" entry, and flip_available says so.
    monkeypatch.setitem(sys.modules, "flip_evaluator", None)     # import raises ImportError
    assert not val.flip_available() and "flip" not in compare(a, b, setup)


@pytest.mark.slow
def test_training_fit_renders_the_images_own_pairs(material, tmp_path):
    """oracle.training_fit compares the stored targets with the exact BTF of the same
    pairs: the targets' noise falls as 1 / sqrt(spp) (4x the samples: half the error;
    mismatched pairs would not fall), and the network's error does not depend on the
    targets' spp."""
    from neubtf_mi.evaluate.oracle import training_fit
    data, weights = material
    fine = tmp_path / "fine"
    assert neubtf(["generate", "--preset", "bumps", "--resolution", "16", "--directions", "16",
                   "--lods", "1", "--spp", "4", "--no-progress", "--out", str(fine)]) == 0
    coarse, sharp = (training_fit(weights, d, images=8, spp=256, bands=((0, 90),))[0]
                     for d in (data, fine))
    assert coarse["texels"] == sharp["texels"] == 8 * 16 * 16
    assert 1.6 < coarse["target"] / sharp["target"] < 2.5, (coarse, sharp)
    assert abs(coarse["model"] / sharp["model"] - 1) < 0.05
    assert coarse["model_vs_target"] > coarse["model"] > 0
