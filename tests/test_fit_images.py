"""Fitting a material to images (neubtf_mi/render/fit_images.py, ``neubtf fit-images``).

Known answer: a fresh material fitted to renders of a flat Lambertian plane
of albedo ``a`` renders those images again (and ``rho = a / pi`` where they see it).
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.cli import main
from neubtf_mi.model import NeuralBTF, poster_config, weights
from neubtf_mi.model.importance_sampler import ImportanceSampler, SamplerConfig
from neubtf_mi.render.bsdf import in_memory
from neubtf_mi.render.fit_images import FitError, ImageFit, Target, fit_images
from neubtf_mi.train.options import FitOptions
from neubtf_mi.train.checkpoint import checkpoint_path

from helpers import BIT_EXACT, Killed, stop_at
from lambert_targets import (ALBEDO, RES, VIEWS, fresh, lambert_image, scene_dict,
                             targets_for)

def worst_ratio_error(targets):
    """max over the seen pixels of |render / Lambertian - 1|, at 256 spp (another seed)."""
    worst = 0.0
    for (o, t), tg in zip(VIEWS, targets):
        with dr.suspend_grad():
            img = np.array(mi.render(tg.scene, spp=256, seed=7))
        ref = lambert_image(o, t, seed=7)
        seen = ref.mean(-1) > 0.02
        worst = max(worst, float(np.abs(img[seen] / ref[seen] - 1).max()))
    return worst


def seen_errors(model, targets) -> float:
    """max |rho pi / a - 1| at every pixel centre's hit of every image, under that
    image's light and from its camera: the model at each texel the images see, in
    the directions they see it from."""
    worst = 0.0
    for (_, theta), t in zip(VIEWS, targets):
        idx = dr.arange(mi.UInt32, RES * RES)
        pos = mi.Vector2f(mi.Float(idx % RES) + 0.5, mi.Float(idx // RES) + 0.5) / RES
        with dr.suspend_grad():
            ray, _ = t.scene.sensors()[0].sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
            si = t.scene.ray_intersect(ray)
            rho, _ = model.reflectance(si.uv, mi.Vector3f(math.sin(theta), 0.0, math.cos(theta)),
                                       si.wi, 0.0)
        got = np.stack([np.array(c) for c in (rho.x, rho.y, rho.z)], -1) * math.pi
        seen = np.array(si.is_valid())
        assert seen.sum() > 100
        worst = max(worst, float(np.abs(got[seen] / np.array(ALBEDO) - 1).max()))
    return worst


@pytest.mark.slow
def test_fresh_material_recovers_a_lambertian_plane(one_thread):
    model = fresh()
    targets = targets_for(model)
    before = worst_ratio_error(targets)
    r = fit_images(model, targets, FitOptions(steps=600, lr=1e-2, spp=4), eval_every=600)
    after = worst_ratio_error(targets)
    # Measured: 1.1 % worst pixel after 600 steps at one thread, the same every run
    # (unfitted: 100 %). At two threads the gradient sums vary the fit: 0.7-1.3 %,
    # and 3.4-3.6 % in 2 of 12 runs, hence one thread. The renders' own noise is in
    # it: the 2 % criterion is the noise-free one below.
    assert before > 0.3 and after < 0.03, (before, after)
    loss = r.history["image_loss"]
    assert loss[-1][1] < 1e-3, loss
    assert not any(dr.grad_enabled(v) for v in model.params().values())
    # rho = a / pi wherever the images see the plane, as they see it: within 2 %
    # (measured: 2.5 % after 200 steps, 1.1 % after 400, 0.7 % after 600).
    seen = seen_errors(model, targets)
    print(after, seen)
    assert seen < 0.02, seen


@pytest.mark.slow
def test_configuration_5_fits_to_images_with_its_lobe(one_thread):
    """fit-images through configuration 5 (the lobe, with a gain, in the rendered BSDF):
    the image loss falls and the lobe's rows of the decoder move with the rest."""
    model = NeuralBTF.create(poster_config(5, resolution=8, hidden=16, parallax=False, seed=1,
                                           lobe_gain=4.0))
    targets = targets_for(model)
    before = worst_ratio_error(targets)
    start = model.decoder.layers()[-1][1].copy()
    r = fit_images(model, targets, FitOptions(steps=150, lr=1e-2, spp=4), eval_every=150)
    loss = r.history["image_loss"]
    assert np.isfinite(loss[-1][1]) and worst_ratio_error(targets) < 0.5 * before, loss
    assert np.abs(model.decoder.layers()[-1][1][3:] - start[3:]).max() > 1e-3


@pytest.mark.parametrize("fit", [pytest.param("pyramids", marks=pytest.mark.slow), "mlps"])
def test_fit_switches_leave_the_other_parameters(fit):
    model = fresh()
    start = {k: np.array(v.numpy()) for k, v in model.params().items()}
    fit_images(model, targets_for(model)[:1], FitOptions(steps=2, spp=1, fit=fit),
               eval_every=2)
    for key, value in model.params().items():
        moved = not np.array_equal(np.array(value.numpy()), start[key])
        assert moved == key.endswith("." + fit[:-1]), key


@BIT_EXACT
def test_resume_after_interrupt_gives_the_same_weights(tmp_path, one_thread):
    opts = FitOptions(steps=6, spp=1, images_per_step=1)

    def run(out, **kw):
        model = fresh()
        return fit_images(model, targets_for(model), opts, output=out, eval_every=3,
                          checkpoint_every=2, **kw)
    straight, resumed = tmp_path / "straight.npz", tmp_path / "resumed.npz"
    run(straight)
    with pytest.raises(Killed):
        run(resumed, callback=stop_at(3))
    assert not resumed.exists() and checkpoint_path(resumed).exists()
    r = run(resumed)
    assert r.info["image_fit"]["resumed_from"] == 2
    a, b = weights.read(straight)[1], weights.read(resumed)[1]
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.slow
def test_gradients_are_finite_at_grazing_views():
    # camera and light 87 degrees from the normal
    g = math.radians(87)
    model = fresh()
    sc = mi.load_dict(scene_dict({"type": "neubtf", "weights": in_memory(model)},
                                 (2.5 * math.sin(g), 0.0, 2.5 * math.cos(g)), g))
    params = mi.traverse(sc)
    keys = [k for k in params.keys() if k.endswith((".pyramid", ".mlp"))]
    for k in keys:
        dr.enable_grad(params[k])
    params.update()
    img = mi.render(sc, params, spp=4, seed=1)
    dr.backward(dr.mean(dr.square(img), axis=None))
    for k in keys:
        grad = np.array(dr.grad(params[k]).numpy())
        assert np.all(np.isfinite(grad)) and np.any(grad != 0), k


# --------------------------------------------------------------------------- the command

SCENE_XML = """<scene version="3.0.0">
  <integrator type="prb"><integer name="max_depth" value="2"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="30"/>
    <transform name="to_world"><lookat origin="0.4, -0.6, 2.2" target="0, 0, 0" up="0, 1, 0"/>
    </transform>
    <film type="hdrfilm"><integer name="width" value="{res}"/>
      <integer name="height" value="{res}"/><rfilter type="box"/>
      <string name="pixel_format" value="rgb"/></film>
  </sensor>
  <shape type="rectangle">{bsdf}</shape>
  {extra}
  <emitter type="directional"><vector name="direction" value="-0.56, 0, -0.83"/>
    <rgb name="irradiance" value="2"/></emitter>
</scene>
"""


@pytest.fixture
def files(tmp_path):
    """A material (with a sampler), a scene of it, and its target image."""
    model = fresh()
    model.sampler = ImportanceSampler.create(SamplerConfig(bins=4, bands=1, hidden=8),
                                             model.cfg.features)
    material = tmp_path / "m.npz"
    weights.save(model, material)
    scene = tmp_path / "scene.xml"
    neubtf = '<bsdf type="neubtf" weights="m.npz"/>'
    scene.write_text(SCENE_XML.format(res=RES, bsdf=neubtf, extra=""))
    lam = tmp_path / "lambert.xml"
    lam.write_text(SCENE_XML.format(
        res=RES, extra="", bsdf='<bsdf type="diffuse"><rgb name="reflectance" '
                                'value="0.5, 0.3, 0.2"/></bsdf>'))
    image = tmp_path / "target.exr"
    mi.Bitmap(mi.render(mi.load_file(str(lam)), spp=64)).write(str(image))
    return tmp_path, material, scene, image


@pytest.mark.slow
def test_cli_fits_and_drops_the_sampler(files, capsys):
    tmp, material, scene, image = files
    out = tmp / "fitted.npz"
    args = ["fit-images", str(scene), str(image), "--material", str(material), "-o", str(out),
            "--steps", "3", "--set", "image_fit.spp=1", "--no-progress"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "written without it" in err and "neubtf train-sampler" in err
    fitted = weights.load(out)
    assert fitted.sampler is None
    assert weights.info(out)["info"]["image_fit"]["sampler_dropped"] is True
    from neubtf_mi.train.recipe import Recipe
    recorded = Recipe.load(out)          # the recipe of the fit, on the material's own
    assert (recorded.image_fit.steps, recorded.image_fit.spp) == (3, 1)
    start = weights.read(material)[1]
    assert not np.array_equal(weights.read(out)[1]["decoder.mlp.0.weight"],
                              start["decoder.mlp.0.weight"])
    assert main(args) == 1
    assert "already exists; pass --overwrite" in capsys.readouterr().err


def _error(capsys, args) -> str:
    assert main(args) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_cli_bad_inputs_each_get_their_error(files, capsys):
    tmp, material, scene, image = files
    common = ["--material", str(material), "-o", str(tmp / "o.npz"), "--steps", "1",
              "--no-progress"]
    fit = lambda *paths, extra=(): _error(capsys, ["fit-images", *map(str, paths), *common,
                                                   *extra])
    # an image of another size than the film
    small = tmp / "small.exr"
    mi.Bitmap(np.ones((8, 8, 3), np.float32)).write(str(small))
    assert "8 x 8 pixels, its scene's film 16 x 16" in fit(scene, small)
    # NaN pixels
    nan = tmp / "nan.exr"
    data = np.ones((RES, RES, 3), np.float32)
    data[3, 4, 1] = np.nan
    mi.Bitmap(data).write(str(nan))
    assert "nan.exr: 1 pixels are NaN or infinite" in fit(scene, nan)
    # a scene without a neubtf BSDF
    plain = tmp / "plain.xml"
    plain.write_text(SCENE_XML.format(res=RES, bsdf='<bsdf type="diffuse"/>', extra=""))
    assert "plain.xml: the scene has no neubtf BSDF" in fit(plain, image)
    # several, and no --bsdf-id
    two = tmp / "two.xml"
    second = ('<shape type="sphere" id="ball"><float name="radius" value="0.1"/>'
              '<bsdf type="neubtf" weights="m.npz"><float name="lod" value="1"/></bsdf></shape>')
    # (a second BSDF identical to the first would be the same object: Mitsuba's XML
    # loader merges equal declarations)
    two.write_text(SCENE_XML.format(res=RES, bsdf='<bsdf type="neubtf" weights="m.npz"/>',
                                    extra=second))
    err = fit(two, image)
    assert "two.xml: the scene has 2 neubtf BSDFs" in err and "--bsdf-id" in err
    assert "ball.bsdf" in err
    assert "names no neubtf BSDF" in fit(two, image, extra=("--bsdf-id", "nothing"))
    # a PNG without --srgb
    png = tmp / "target.png"
    mi.Bitmap(np.full((RES, RES, 3), 128, np.uint8)).write(str(png))
    assert "target.png: not a linear image" in fit(scene, png)
    assert "--srgb" in fit(scene, png)
    # pairs
    assert "odd" in fit(scene, image, scene)


def test_bsdf_id_selects_one_of_several(files, capsys):
    tmp, material, scene, image = files
    two = tmp / "two.xml"
    second = ('<shape type="sphere" id="ball"><float name="radius" value="0.1"/>'
              '<transform name="to_world"><translate z="3"/></transform>'
              '<bsdf type="neubtf" weights="m.npz"><float name="lod" value="1"/></bsdf></shape>')
    # (a second BSDF identical to the first would be the same object: Mitsuba's XML
    # loader merges equal declarations)
    two.write_text(SCENE_XML.format(res=RES, bsdf='<bsdf type="neubtf" weights="m.npz"/>',
                                    extra=second))
    out = tmp / "o.npz"
    assert main(["fit-images", str(two), str(image), "--material", str(material), "-o",
                 str(out), "--steps", "1", "--set", "image_fit.spp=1", "--no-progress",
                 "--bsdf-id", "ball"]) == 0
    assert out.exists()


@pytest.mark.slow
def test_options_and_targets_are_checked():
    with pytest.raises(ValueError, match="fit='decoder'"):
        FitOptions(fit="decoder")
    with pytest.raises(ValueError, match="spp=0"):
        FitOptions(spp=0)
    model = fresh()
    t = targets_for(model)[0]
    t.image = t.image[..., :1]
    with pytest.raises(FitError, match=r"view0: expected an RGB image"):
        fit_images(model, [t], FitOptions(steps=1))
    other = fresh()
    t = targets_for(NeuralBTF.create(poster_config(3, resolution=16, hidden=16,
                                                   parallax=False)))[0]
    with pytest.raises(FitError, match="another configuration"):
        fit_images(other, [t], FitOptions(steps=1))


@pytest.mark.slow
def test_without_the_hinge_a_dead_output_stays_black():
    # The fresh material's green output starts negative: the render clamps it to 0,
    # which has no gradient, so only the hinge (FitOptions.hinge_queries) revives it.
    model = fresh()
    targets = targets_for(model)
    fit_images(model, targets, FitOptions(steps=20, lr=1e-2, spp=2, hinge_queries=0),
               eval_every=20)
    with dr.suspend_grad():
        img = np.array(mi.render(targets[0].scene, spp=4, seed=7))
    assert img[..., 1].max() == 0.0
    assert img[..., 0].max() > 0.0


def test_the_loss_counts_only_masked_pixels():
    model = fresh()
    t = targets_for(model)[0]
    mask = np.zeros(t.image.shape[:2], bool)
    mask[2:9, 3:12] = True
    t.mask = mask
    t.image = t.image.copy()
    t.image[~mask] = 100.0            # what the mask leaves out cannot matter
    fit = ImageFit(model, [t], FitOptions(steps=1, loss="mse"))
    with dr.suspend_grad():
        img = fit.render(0, 5)
        got = float(fit.image_loss(0, img)[0])
    d = np.array(img)[mask] - t.image[mask]
    assert got == pytest.approx(10.0 * np.mean(d * d), rel=1e-5)
    assert got < 1.0


def test_cli_alpha_mask(files, capsys):
    tmp, material, scene, image = files
    rgb = np.array(mi.Bitmap(str(image)))[..., :3]
    alpha = np.zeros(rgb.shape[:2] + (1,), np.float32)
    alpha[4:12, 4:12] = 1.0
    rgba = tmp / "masked.exr"
    mi.Bitmap(np.concatenate([rgb, alpha], -1), mi.Bitmap.PixelFormat.RGBA).write(str(rgba))
    out = tmp / "o.npz"
    base = ["fit-images", str(scene), "--material", str(material), "-o", str(out),
            "--steps", "1", "--set", "image_fit.spp=1", "--no-progress", "--alpha-mask"]
    assert main(base[:2] + [str(rgba)] + base[2:]) == 0
    assert out.exists()
    capsys.readouterr()
    rgb_only = tmp / "rgb.exr"
    mi.Bitmap(rgb).write(str(rgb_only))
    err = _error(capsys, base[:2] + [str(rgb_only)] + base[2:] + ["--overwrite"])
    assert "rgb.exr: --alpha-mask, but the image has no alpha channel" in err


@pytest.mark.slow
def test_the_integrator_must_be_differentiable():
    model = fresh()
    t = targets_for(model)[:1]
    with pytest.raises(FitError, match="'path' is not differentiable"):
        ImageFit(model, t, FitOptions(integrator="path"))
    with pytest.raises(FitError, match="'nonesuch'"):
        ImageFit(model, t, FitOptions(integrator="nonesuch"))
    t[0].scene = mi.load_dict({**scene_dict({"type": "neubtf", "weights": in_memory(model)},
                                            *VIEWS[0]), "integrator": {"type": "path"}})
    t[0].bsdf = None
    with pytest.raises(FitError, match="view0: its scene's integrator is not differentiable"):
        ImageFit(model, t, FitOptions(integrator="scene"))
    ImageFit(model, targets_for(model)[:1], FitOptions(integrator="scene"))   # prb: accepted


@pytest.mark.parametrize("integrator", [pytest.param("prb", marks=pytest.mark.slow), "neubtf_path"])
def test_a_render_of_more_than_max_paths_runs_in_passes(integrator):
    from neubtf_mi.seeds import SEED_STRIDE
    model = fresh()
    t = targets_for(model)[:1]
    # neubtf_path: 2 spp a half, over max_paths, so not crossed: mi.render's two renders
    opts = FitOptions(steps=2, spp=4, max_paths=RES * RES, integrator=integrator)
    fit = ImageFit(model, t, opts)
    assert not fit.crossed(0)
    with dr.suspend_grad():
        got = np.array(fit.render(0, 11))
        one = [np.array(mi.render(t[0].scene, spp=1, seed=11 + k * SEED_STRIDE,
                                  integrator=fit.integrator)) for k in range(4)]
    np.testing.assert_allclose(got, np.mean(one, axis=0), rtol=1e-6, atol=1e-7)
    assert not np.array_equal(one[0], one[1])
    start = np.array(model.params()["decoder.mlp"].numpy())
    fit_images(model, t, opts, eval_every=2)
    moved = np.array(model.params()["decoder.mlp"].numpy())
    assert np.all(np.isfinite(moved)) and not np.array_equal(moved, start)


@pytest.mark.slow
def test_a_crossed_step_pairs_each_half_with_the_other():
    """Under neubtf_path a step traces its samples once: the gradient is
    ``(g(I_a) . dI_b + g(I_b) . dI_a) / 2`` (g the loss's derivative), each half's
    image against the other's derivative. Checked along the gradient itself with
    central differences of the two halves' renders; pairing each half with its
    own derivative (a biased estimate of the squared error's gradient) is off."""
    model = fresh()
    # under a sky (BSDF samples reach it): noisy halves; under the sun alone the
    # plane's image is nearly noise-free and the two pairings agree
    (origin, theta), = VIEWS[:1]
    sky = {"sky": {"type": "constant", "radiance": {"type": "rgb", "value": 0.5}}}
    sc = mi.load_dict({**scene_dict({"type": "neubtf", "weights": in_memory(model)},
                                    origin, theta), **sky})
    # the target: the material's own image (more samples, other seeds), so that
    # the residuals are the halves' noise, where the pairing matters
    with dr.suspend_grad():
        own_image = np.array(mi.render(sc, spp=64, seed=99))
    t = [Target(sc, own_image, name="sky")]
    fit = ImageFit(model, t, FitOptions(spp=4, loss="mse", hinge_queries=0))
    assert fit.crossed(0)
    key = "decoder.mlp"
    value, surrogate = fit.crossed_halves(0, 5)
    dr.backward(surrogate)
    g = np.array(dr.grad(fit.opt[key]).numpy(), np.float64)
    w0 = np.array(fit.opt[key].numpy())
    sensor = t[0].scene.sensors()[0]

    def halves(w):
        mi.set_property(model.params()[key], mi.Float(w))
        with dr.suspend_grad():
            return [np.array(fit.integrator.trace(t[0].scene, sensor, 5, k, 2, 4), np.float64)
                    for k in (0, 1)]
    direction = g / np.linalg.norm(g)
    h = 1e-3 * np.linalg.norm(w0)
    plus, minus, at = halves(w0 + h * direction), halves(w0 - h * direction), halves(w0)
    deriv = [(p - m) / (2 * h) for p, m in zip(plus, minus)]
    grads = [np.array(fit.loss_gradient(0, mi.TensorXf(img.astype(np.float32))), np.float64)
             for img in at]
    crossed = 0.5 * (np.sum(grads[0] * deriv[1]) + np.sum(grads[1] * deriv[0]))
    own = 0.5 * (np.sum(grads[0] * deriv[0]) + np.sum(grads[1] * deriv[1]))
    along = float(np.dot(g, direction))
    print(along, crossed, own)
    assert abs(crossed - along) <= 0.01 * abs(along)
    assert abs(own - along) > 0.05 * abs(along)
    assert float(value[0]) == pytest.approx(
        float(fit.image_loss(0, mi.TensorXf(((at[0] + at[1]) / 2).astype(np.float32)))[0]),
        rel=1e-5)


def test_images_are_read_at_one_thread(files, one_thread):
    # mi.Bitmap's EXR reader alone never returns at one Dr.Jit thread
    from neubtf_mi.render.fit_images import load_target_image
    rgb, alpha = load_target_image(files[3])
    assert rgb.shape == (RES, RES, 3) and dr.thread_count() == 1
