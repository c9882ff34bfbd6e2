"""Physical checks of the BTF generator (issue 3, item 4) and the generate/preview CLI.

Tiny patches (16-32 texels), few directions: the whole file runs in well under a minute
on 2 cores. Every check compares against an independent expectation (analytic value,
a second rendering with one switch flipped, or a geometric prediction), so it fails if
the physics or the direction convention is wrong.
"""

from __future__ import annotations

import numpy as np
import pytest

import neubtf_mi  # noqa: F401  (first: points Dr.Jit at a working libLLVM)
from neubtf_mi.data.dataset import load_dataset
from neubtf_mi.variant import ensure_variant
from neubtf_mi.data.directions import direction_pairs, ubo_directions
from neubtf_mi.data.generate import Effects, PatchRenderer, generate
from neubtf_mi.data.presets import PRESETS

ensure_variant()


def _dir(theta_deg, phi_deg=0.0):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], np.float32)


def _pairs(*pairs):
    wi = np.stack([_dir(*a) for a, _ in pairs])
    wo = np.stack([_dir(*b) for _, b in pairs])
    return wi, wo


ALL_ON = Effects(parallax=True, shadows=True, interreflections=2, prefilter=True)
DIRECT = Effects(parallax=True, shadows=False, interreflections=0, prefilter=False)


@pytest.fixture(scope="module")
def bumpy():
    height, albedo = PRESETS["bumps"](24, seed=1)
    return PatchRenderer(height, np.full_like(albedo, 0.7), height_scale=0.12, bsdf="diffuse")


def test_flat_lambertian_is_albedo_cos_over_pi():
    a = 0.6
    r = PatchRenderer(np.zeros((16, 16)), np.full((16, 16, 3), a, np.float32),
                      height_scale=0.05)
    wi, wo = _pairs(((0, 0), (0, 0)), ((60, 30), (20, 200)), ((75, 270), (70, 45)),
                    ((40, 120), (80, 300)))
    img = r.render(wi, wo, [0, 1, 2], spp=4, seed=3, effects=ALL_ON)
    expected = a * wi[:, 2] / np.pi
    np.testing.assert_allclose(img, np.broadcast_to(expected[:, None, None, None, None],
                                                    img.shape), rtol=0.01)


def test_shadows_darken_grazing_light_and_never_brighten(bumpy):
    wi, wo = _pairs(((78, 0), (0, 0)), ((75, 135), (40, 300)), ((0, 0), (30, 90)))
    off = bumpy.render(wi, wo, [0], 4, 7, DIRECT)
    on = bumpy.render(wi, wo, [0], 4, 7, Effects(True, True, 0, False))
    assert (on <= off + 1e-6).all(), "a shadow ray added light"
    grazing = on[:2].mean() / off[:2].mean()
    assert grazing < 0.85, f"grazing light barely shadowed ({grazing:.3f})"
    # Light from straight above casts (almost) no shadows on a height field.
    assert on[2].mean() / off[2].mean() > 0.97


def test_interreflections_never_darken_a_diffuse_patch(bumpy):
    wi, wo = _pairs(((60, 0), (10, 0)), ((30, 200), (50, 100)))
    off = bumpy.render(wi, wo, [0], 4, 11, Effects(True, True, 0, False))
    on = bumpy.render(wi, wo, [0], 4, 11, Effects(True, True, 2, False))
    assert (on >= off - 1e-6).all(), "interreflections removed light"
    assert on.mean() > 1.02 * off.mean(), "interreflections added no light"


def _box(img, k):
    """Periodic box filter of width 2^k texels centred on each texel centre."""
    if k == 0:
        return img
    m = 2 ** (k - 1)
    w = np.ones(2 * m + 1)
    w[[0, -1]] = 0.5
    w /= w.sum()
    out = img
    for axis in (0, 1):
        out = sum(wt * np.roll(out, s, axis=axis) for wt, s in zip(w, range(-m, m + 1)))
    return out


def test_prefiltered_levels_match_box_filtered_level0():
    rng = np.random.default_rng(0)
    albedo = rng.uniform(0.05, 0.95, (16, 16, 3)).astype(np.float32)
    r = PatchRenderer(np.zeros((16, 16)), albedo, height_scale=0.0)
    wi, wo = _pairs(((0, 0), (0, 0)), ((50, 40), (30, 250)))
    img = r.render(wi, wo, [0, 1, 2], spp=64, seed=5,
                   effects=Effects(True, True, 0, True))
    for p in range(2):
        base = img[p, 0]
        np.testing.assert_allclose(base, albedo * wi[p, 2] / np.pi, rtol=1e-4)
        for level, k in ((1, 1), (2, 2)):
            expected = _box(base, k)
            assert np.abs(img[p, level] - base).max() > 0.01     # the levels differ...
            np.testing.assert_allclose(img[p, level], expected, rtol=2e-3, atol=1e-5)


@pytest.mark.slow
def test_patch_tiles_seamlessly():
    """Shifting the input maps by half a patch must shift the images the same way
    (rays, shadows and bounces wrap around), and opposite edges of every image join
    like any two neighbouring columns/rows."""
    height, albedo = PRESETS["rocks"](16, seed=2)
    wi, wo = _pairs(((70, 20), (60, 200)), ((50, 100), (0, 0)))
    eff = Effects(True, True, 1, False)
    base = PatchRenderer(height, albedo, height_scale=0.1).render(wi, wo, [0], 16, 1, eff)
    shift = (8, 5)
    rolled = PatchRenderer(np.roll(height, shift, (0, 1)), np.roll(albedo, shift, (0, 1)),
                           height_scale=0.1).render(wi, wo, [0], 16, 1, eff)
    back = np.roll(rolled, (-shift[0], -shift[1]), (2, 3))
    noise = PatchRenderer(height, albedo, height_scale=0.1).render(wi, wo, [0], 16, 99, eff)
    err = np.abs(back - base).mean()
    noise_err = np.abs(noise - base).mean()          # Monte Carlo noise alone
    assert err < 1.3 * noise_err, f"the patch does not tile: {err:.5f} vs noise {noise_err:.5f}"
    _assert_edges_match(base.reshape(-1, 16, 16, 3))


def _assert_edges_match(images, slack=1.3):
    """The step across the wrap-around (last -> first column/row) is no larger than the
    steps between neighbouring columns/rows inside the image."""
    for img in images:
        for axis in (0, 1):
            steps = np.abs(np.diff(img, axis=axis, append=np.take(img, [0], axis=axis)))
            per_line = steps.mean(axis=tuple(a for a in (0, 1, 2) if a != axis))
            seam, interior = per_line[-1], per_line[:-1]
            assert seam <= slack * interior.max() + 1e-6, \
                f"seam along axis {axis}: {seam} vs at most {interior.max()} inside"


def _pillar(res=32):
    """A square block (8 x 8 texels, height 1) in the middle of a flat floor."""
    height = np.zeros((res, res), np.float32)
    albedo = np.full((res, res, 3), 0.2, np.float32)
    s = slice(res // 2 - 4, res // 2 + 4)
    height[s, s] = 1
    albedo[s, s] = 0.8
    return height, albedo


def _centroid_x(img, threshold):
    bright = img.mean(-1) > threshold
    return np.nonzero(bright)[1].mean()


def test_wi_is_light_and_wo_is_view(tmp_path):
    """Light from +x casts a shadow towards -x and does not move the block; viewing from
    +x moves the (raised) block top towards -x and casts no shadow. Read back from the
    stored dataset, so swapped arrays fail too."""
    height, albedo = _pillar()
    tilted, top = _dir(60, 0), _dir(0, 0)
    wi = np.stack([tilted, top])
    wo = np.stack([top, _dir(45, 0)])
    path = generate(height, albedo, tmp_path / "pillar", height_scale=0.25,
                    directions=(wi, wo), lods=1, spp=4, interreflections=0,
                    test_fraction=0.0, progress=False)
    ds = load_dataset(path)
    light_side = int(np.argmax(ds.wi[:, 0]))     # the image lit from +x
    view_side = int(np.argmax(ds.wo[:, 0]))      # the image seen from +x
    assert light_side != view_side
    lit = np.asarray(ds.rgb[light_side], np.float32)
    seen = np.asarray(ds.rgb[view_side], np.float32)
    rows = slice(13, 19)
    left, right = lit[rows, 4:11].mean(), lit[rows, 21:28].mean()
    assert left < 0.2 * right, "no shadow on the side away from the light"
    floor = 0.2 * np.cos(np.radians(60)) / np.pi
    assert right == pytest.approx(floor, rel=0.05)
    assert abs(_centroid_x(lit, 0.5 * 0.8 * 0.5 / np.pi) - 15.5) < 1.0   # no parallax
    # Seen from 45 deg: the block top (0.234 above the mean plane) appears shifted by
    # 0.234 patch widths = 7.5 texels towards -x; light from above: no cast shadows.
    assert _centroid_x(seen, 0.5 * 0.8 / np.pi) == pytest.approx(15.5 - 7.5, abs=1.5)
    floor_far = seen[2:6, 22:30].mean()
    assert floor_far == pytest.approx(0.2 / np.pi, rel=0.05)


def test_direction_sets():
    wi, wo = direction_pairs(64, "stratified", seed=0)
    for v in (wi, wo):
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1, atol=1e-5)
        assert (v[:, 2] >= np.cos(np.radians(80)) - 1e-6).all()
    # Latin hypercube: every 1/64 slice of cos(theta_i) holds exactly one sample.
    z = (1 - wi[:, 2]) / (1 - np.cos(np.radians(80)))
    assert sorted(np.floor(z * 64).astype(int)) == list(range(64))
    ubo = ubo_directions()
    assert ubo.shape == (81, 3) and np.isclose(np.degrees(np.arccos(ubo[:, 2])).max(), 75)
    wi, wo = direction_pairs(100, "ubo2003", seed=0)
    assert len(np.unique(np.concatenate([wi, wo], 1), axis=0)) == 100
    with pytest.raises(ValueError, match="distribution must be one of.*got 'ubo'"):
        direction_pairs(4, "ubo")


# ----------------------------------------------------------------------------- CLI

def _cli(*argv):
    from neubtf_mi.cli import main
    return main(list(argv))


def _write_png(path, array):
    import mitsuba as mi
    mi.Bitmap(np.ascontiguousarray(array)).write(str(path))


def test_cli_generate_from_images_and_preview(tmp_path, capsys):
    rng = np.random.default_rng(0)
    grey = (rng.random((20, 12)) * 255).astype(np.uint8)             # any size
    _write_png(tmp_path / "h.png", grey)
    _write_png(tmp_path / "a.png", np.full((7, 9, 3), 188, np.uint8))  # sRGB 188 ~ 0.5
    out = tmp_path / "mat"
    assert _cli("generate", "--height", str(tmp_path / "h.png"), "--albedo",
                str(tmp_path / "a.png"), "--resolution", "8", "--directions", "6",
                "--lods", "2", "--spp", "1", "--no-progress", "--out", str(out)) == 0
    ds = load_dataset(out)
    assert ds.rgb.shape == (12, 8, 8, 3) and ds.effects["interreflections"] == 1
    assert ds.meta["version"] == 2 and ds.meta["directions"] == "per image"
    (tmp_path / "mine").mkdir()                  # the mode of a folder the user makes
    assert out.stat().st_mode & 0o777 == (tmp_path / "mine").stat().st_mode & 0o777
    top = np.load(out / "source_albedo.npy")
    np.testing.assert_allclose(top, 0.5, atol=0.01)                  # sRGB decoded
    assert _cli("preview", str(out), "-o", str(tmp_path / "sheet.png")) == 0
    assert (tmp_path / "sheet.png").stat().st_size > 1000
    # Refuses to clobber, names the path.
    assert _cli("generate", "--height", str(tmp_path / "h.png"), "--resolution", "8",
                "--directions", "2", "--no-progress", "--out", str(out)) == 1
    assert str(out) in capsys.readouterr().err


@pytest.mark.parametrize("argv, needle", [
    (["--height", "missing.png"], "missing.png"),
    (["--height", "colour.png"], "grey"),
    (["--preset", "bumps", "--height-scale", "-1"], "--height-scale"),
    (["--preset", "bumps", "--resolution", "1"], "--resolution"),
])
def test_cli_generate_bad_input(tmp_path, capsys, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    colour = np.zeros((4, 4, 3), np.uint8)
    colour[..., 0] = 255
    _write_png(tmp_path / "colour.png", colour)
    assert _cli("generate", *argv, "--out", str(tmp_path / "x"), "--no-progress") == 1
    assert needle in capsys.readouterr().err


@pytest.mark.slow
def test_cli_generate_all_presets(tmp_path):
    assert _cli("generate", "--preset", "all", "--resolution", "16", "--directions", "2",
                "--lods", "1", "--spp", "9", "--interreflections", "0", "--no-progress",
                "--out", str(tmp_path / "suite")) == 0
    made = sorted(p.name for p in (tmp_path / "suite").iterdir())
    assert made == sorted(PRESETS) and len(made) >= 5
    for name in made:
        ds = load_dataset(tmp_path / "suite" / name)
        assert ds.meta["material"] == name and ds.meta["producer"]["preset"] == name
        _assert_edges_match(np.asarray(ds.rgb, np.float32))


def test_default_levels_reach_one_texel(tmp_path):
    # 8² texels: levels 0..3, the last one a footprint of the whole tile.
    height, albedo = np.zeros((8, 8), np.float32), np.full((8, 8, 3), 0.5, np.float32)
    path = generate(height, albedo, tmp_path / "flat", height_scale=0.1, directions=2,
                    spp=1, interreflections=0, test_fraction=0.0, progress=False)
    assert load_dataset(path).lods == [0.0, 1.0, 2.0, 3.0]
    from neubtf_mi.cli.generate import _levels
    assert _levels("all") is None and _levels("3") == 3


def test_directions_auto_follows_the_base_bsdf(tmp_path, capsys):
    """Glossy plastics get 1,024 pairs per image by default, the others 256."""
    from neubtf_mi.data.directions import default_pairs
    assert default_pairs("roughplastic", 0.2) == default_pairs("roughplastic", 0.3) == 1024
    assert default_pairs("roughplastic", 0.4) == default_pairs("diffuse", 0.1) == 256
    assert default_pairs("roughconductor", 0.25) == 256
    h = np.zeros((4, 4), np.float32)
    a = np.full((4, 4, 3), 0.5, np.float32)
    kw = dict(height_scale=0.0, lods=1, spp=1, interreflections=0, progress=False,
              test_fraction=0.0)
    glossy = load_dataset(generate(h, a, tmp_path / "g", bsdf="roughplastic", roughness=0.2,
                                   **kw))
    diffuse = load_dataset(generate(h, a, tmp_path / "d", **kw))
    assert (len(glossy), len(diffuse)) == (1024, 256)
    with pytest.raises(SystemExit):
        _cli("generate", "--preset", "bumps", "--directions", "many", "--out",
             str(tmp_path / "x"))
    assert "neither 'auto' nor a number" in capsys.readouterr().err


@pytest.mark.slow
def test_per_texel_auto_follows_the_base_bsdf(tmp_path):
    """Glossy bases (conductors, plastics) get per-texel data by default, diffuse ones
    per image; explicit pairs stay per image, and --per-image overrides the choice."""
    h = np.zeros((4, 4), np.float32)
    a = np.full((4, 4, 3), 0.5, np.float32)
    kw = dict(height_scale=0.0, lods=1, spp=1, interreflections=0, progress=False,
              directions=8)
    metal = load_dataset(generate(h, a, tmp_path / "m", bsdf="roughconductor", **kw))
    plastic = load_dataset(generate(h, a, tmp_path / "p", bsdf="roughplastic", **kw))
    diffuse = load_dataset(generate(h, a, tmp_path / "d", bsdf="diffuse", **kw))
    assert metal.per_texel and plastic.per_texel and not diffuse.per_texel
    pairs = tuple(np.tile(np.float32([[0, 0, 1]]), (4, 1)) for _ in range(2))
    explicit = load_dataset(generate(h, a, tmp_path / "e", bsdf="roughconductor",
                                     **{**kw, "directions": pairs}))
    assert not explicit.per_texel
    _write_png(tmp_path / "h.png", np.full((4, 4), 128, np.uint8))
    for flag, per_texel in (("--per-image", False), ("--per-texel", True)):
        out = tmp_path / flag.strip("-")
        assert _cli("generate", "--height", str(tmp_path / "h.png"), "--bsdf", "roughconductor",
                    "--directions", "8", "--lods", "1", "--spp", "1", flag,
                    "--no-progress", "--out", str(out)) == 0
        assert load_dataset(out).per_texel is per_texel
    with pytest.raises(ValueError, match="per_texel must be"):
        generate(h, a, tmp_path / "bad", per_texel="yes", **kw)
