"""Tabulated BTFs: ``neubtf factorise`` and the ``btftable`` BSDF (known answers,
sampling, both transport modes, hostile inputs)."""

from __future__ import annotations

import os

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

from neubtf_mi.cli import main
from neubtf_mi.data import btf_table, load_dataset
from neubtf_mi.data.direction_rings import RingError, direction_rings, ring_weights
from neubtf_mi.data.directions import spherical, ubo_directions
from neubtf_mi.data.generate import generate_preset
from neubtf_mi.data.ubo2014 import YUV_TO_RGB
from neubtf_mi.evaluate import transport
from neubtf_mi.render import btftable

CTX = mi.BSDFContext()
IMPORTANCE = mi.BSDFContext(mi.TransportMode.Importance)


def _generate(out, **kw):
    return generate_preset("bumps", out, resolution=kw.pop("resolution", 8), lods=1, spp=1,
                           progress=False, per_texel=False, **kw)


@pytest.fixture(scope="module")
def ubo_data(tmp_path_factory):
    """A full table: the generator's 81 x 81 UBO2003 pairs of ``bumps`` at 8 x 8 texels
    (rank at most 64), with a held-out split (the table takes both splits)."""
    return _generate(tmp_path_factory.mktemp("ubo") / "bumps", distribution="ubo2003",
                     directions=6561, test_fraction=0.1)


@pytest.fixture(scope="module")
def tables(ubo_data, tmp_path_factory):
    """``{"full", "rank", "k4"}``: the table files of ``ubo_data`` (the rank is 64)."""
    d = tmp_path_factory.mktemp("tables")
    full = btf_table.full_table(ubo_data)
    out = {"full": btf_table.save(full, d / "full.npz"),
           "rank": btf_table.save(btf_table.factorise(full, 64), d / "rank.npz"),
           "k4": btf_table.save(btf_table.factorise(full, 4), d / "k4.npz")}
    return out


def _bsdf(path, **params):
    return mi.load_dict({"type": "btftable", "filename": str(path), **params})


def _props(path):
    props = mi.Properties("btftable")
    props["filename"] = str(path)
    return props


def _vec(a):
    a = np.asarray(a, np.float32).reshape(-1, 3)
    return mi.Vector3f(a[:, 0], a[:, 1], a[:, 2])


def _si(uv, wi):
    uv = np.asarray(uv, np.float32).reshape(-1, 2)
    si = dr.zeros(mi.SurfaceInteraction3f, len(uv))
    si.uv = mi.Point2f(uv[:, 0], uv[:, 1])
    si.wi = _vec(wi)
    si.sh_frame = mi.Frame3f(mi.Normal3f(0, 0, 1))
    si.n = mi.Normal3f(0, 0, 1)
    return si


def _eval(bsdf, uv, wi, wo, ctx=CTX):
    return np.array(bsdf.eval(ctx, _si(uv, wi), _vec(wo))).T.reshape(-1, 3)


def _texel_centres(texels, h, w):
    y, x = np.divmod(np.asarray(texels), w)
    return np.stack([(x + 0.5) / w, (y + 0.5) / h], 1)


# ----------------------------------------------------------------------------- factorise

def test_full_rank_factorisation_reproduces_the_table(ubo_data):
    table = btf_table.full_table(ubo_data)
    ds = load_dataset(ubo_data)
    assert (len(table.lights), len(table.views)) == (81, 81) and table.rank_bound == 64
    # the table is the dataset's B / cos(theta_light), both splits
    n = np.arange(0, len(ds), 97)
    l_idx = [int(np.argmin(np.abs(table.lights - ds.wi[i]).sum(1))) for i in n]
    v_idx = [int(np.argmin(np.abs(table.views - ds.wo[i]).sum(1))) for i in n]
    rows = np.array(l_idx) * 81 + np.array(v_idx)
    expect = np.asarray(ds.rgb[n], np.float32).reshape(len(n), -1, 3) / ds.wi[n, 2, None, None]
    np.testing.assert_allclose(table.rho[rows], expect, rtol=1e-6, atol=1e-7)
    full = btf_table.factorise(table, 64)
    assert full.energy["all"] == pytest.approx(1.0, abs=1e-9)
    scale = np.abs(table.rho).max()
    assert np.abs(full.rgb() - table.rho).max() < 1e-5 * scale


def test_truncation_keeps_the_energy_it_reports(ubo_data):
    table = btf_table.full_table(ubo_data)
    yuv = table.rho.astype(np.float64) @ np.linalg.inv(YUV_TO_RGB).T
    previous = 0.0
    for k in (1, 4, 16):
        f = btf_table.factorise(table, k)
        approx = np.einsum("nkc,xkc->nxc", f.angular.astype(np.float64),
                           f.spatial.astype(np.float64))
        for c, name in enumerate("YUV"):
            lost = np.sum((yuv[..., c] - approx[..., c]) ** 2) / np.sum(yuv[..., c] ** 2)
            assert lost == pytest.approx(1 - f.energy[name], abs=1e-5)
        assert previous < f.energy["all"] < 1.0
        previous = f.energy["all"]


def test_cli_factorise_reports_energy_and_bytes_and_info_shows_them(ubo_data, tmp_path, capsys):
    out = tmp_path / "k8.npz"
    assert main(["factorise", str(ubo_data), "-k", "8", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "8 components per channel; energy kept" in text
    size = os.path.getsize(out)
    assert f"{size:,} bytes on disk" in text
    # arrays in memory: lights + views + angular + spatial, float32
    memory = 4 * (2 * 81 * 3 + 81 * 81 * 8 * 3 + 64 * 8 * 3)
    assert f"{memory:,} in memory" in text
    assert main(["info", str(out)]) == 0
    info = capsys.readouterr().out
    assert f"{size:,} bytes on disk" in info and f"{memory:,} bytes in memory" in info
    assert main(["factorise", str(ubo_data), "-k", "full", "-o", str(tmp_path / "f.npz")]) == 0
    assert "the full table" in capsys.readouterr().out


def _one_line_error(capsys, argv, *needles):
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    return err


def test_cli_refuses_k_above_the_rank_and_datasets_that_are_not_tables(ubo_data, tmp_path,
                                                                       capsys):
    out = str(tmp_path / "t.npz")
    _one_line_error(capsys, ["factorise", str(ubo_data), "-k", "65", "-o", out],
                    "-k 65", "rank is at most 64")
    stratified = _generate(tmp_path / "stratified", directions=16, resolution=4)
    _one_line_error(capsys, ["factorise", str(stratified), "-k", "2", "-o", out],
                    "not a full table", "16 of the", "missing")
    levels = generate_preset("bumps", tmp_path / "levels", resolution=4, lods=2, spp=1,
                             directions=4, progress=False, per_texel=False)
    _one_line_error(capsys, ["factorise", str(levels), "-k", "2", "-o", out],
                    "not a full table", "2 levels of detail")
    per_texel = generate_preset("bumps", tmp_path / "texel", resolution=4, lods=1, spp=1,
                                directions=4, progress=False, per_texel=True)
    _one_line_error(capsys, ["factorise", str(per_texel), "-k", "2", "-o", out],
                    "not a full table", "per texel")
    assert not os.path.exists(out)


# ----------------------------------------------------------------------------- the plugin

@pytest.mark.parametrize("which", ["full", "rank"])
def test_the_plugin_returns_the_table_at_tabulated_directions(ubo_data, tables, which):
    ds = load_dataset(ubo_data)
    h, w = ds.resolution
    rng = np.random.default_rng(1)
    images = rng.integers(len(ds), size=400)
    texels = rng.integers(h * w, size=400)
    y, x = np.divmod(texels, w)
    expect = np.asarray(ds.rgb[images, y, x], np.float32)
    bsdf = _bsdf(tables[which])
    # Radiance: eval(si.wi = view, wo = light) is B(light, view)
    got = _eval(bsdf, _texel_centres(texels, h, w), ds.wo[images], ds.wi[images])
    np.testing.assert_allclose(got, expect, rtol=2e-5, atol=2e-6 * expect.max())
    # Importance: si.wi = light, wo = view; the adjoint rho(light, view) cos(theta_view)
    got = _eval(bsdf, _texel_centres(texels, h, w), ds.wi[images], ds.wo[images], IMPORTANCE)
    adjoint = expect / ds.wi[images, 2, None] * ds.wo[images, 2, None]
    np.testing.assert_allclose(got, adjoint, rtol=2e-5, atol=2e-6 * expect.max())


def test_halfway_between_two_directions_of_a_ring_is_their_mean(ubo_data, tables):
    ds = load_dataset(ubo_data)
    table = btf_table.full_table(ubo_data)
    dirs = ubo_directions()                       # ring 45 degrees: indices 19..36
    a, b = dirs[20], dirs[21]
    half = spherical(np.radians(45.0), np.arctan2(a[1], a[0]) + np.pi / 18)
    view = dirs[7]
    li = [int(np.argmin(np.abs(table.lights - d).sum(1))) for d in (a, b)]
    vi = int(np.argmin(np.abs(table.views - view).sum(1)))
    h, w = ds.resolution
    texels = np.arange(h * w)
    uv = _texel_centres(texels, h, w)
    expect = 0.5 * (table.rho[li[0] * 81 + vi] + table.rho[li[1] * 81 + vi]) * half[2]
    got = _eval(_bsdf(tables["full"]), uv, np.repeat([view], len(uv), 0),
                np.repeat([half], len(uv), 0))
    np.testing.assert_allclose(got, expect, rtol=1e-5, atol=1e-7)
    # halfway between two texel centres: their mean
    uv_mid = uv[:1] + [[0.5 / w, 0.0]]
    got = _eval(_bsdf(tables["full"]), uv_mid, [view], [a])
    both = 0.5 * (table.rho[li[0] * 81 + vi][0] + table.rho[li[0] * 81 + vi][1]) * a[2]
    np.testing.assert_allclose(got[0], both, rtol=1e-5)


def test_the_plugin_is_the_documented_interpolation_everywhere(ubo_data, tables):
    """Random directions and uv against the numpy reference (direction_rings.ring_weights
    times bilinear texels), in the full and the factorised file."""
    table = btf_table.full_table(ubo_data)
    h, w = table.resolution
    rng = np.random.default_rng(4)
    n = 300
    light = spherical(np.arccos(rng.uniform(0.05, 1, n)), rng.uniform(-np.pi, np.pi, n))
    view = spherical(np.arccos(rng.uniform(0.05, 1, n)), rng.uniform(-np.pi, np.pi, n))
    uv = rng.uniform(-2, 3, (n, 2))
    il, wl = ring_weights(direction_rings(table.lights), light)
    iv, wv = ring_weights(direction_rings(table.views), view)
    x, y = uv[:, 0] * w - 0.5, uv[:, 1] * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    expect = np.zeros((n, 3))
    for dx, wx in ((0, 1 - fx), (1, fx)):
        for dy, wy in ((0, 1 - fy), (1, fy)):
            xy = np.mod(y0 + dy, h).astype(int) * w + np.mod(x0 + dx, w).astype(int)
            for a in range(4):
                for b in range(4):
                    row = il[:, a] * 81 + iv[:, b]
                    expect += (wx * wy * wl[:, a] * wv[:, b])[:, None] * table.rho[row, xy]
    expect = np.maximum(expect, 0) * light[:, 2:3]
    for which in ("full", "rank"):
        got = _eval(_bsdf(tables[which]), uv, view, light)
        np.testing.assert_allclose(got, expect, rtol=1e-4, atol=1e-5 * expect.max())


def test_ring_weights_are_a_partition_of_unity_and_exact_at_the_directions():
    dirs = ubo_directions()
    rings = direction_rings(dirs)
    assert list(rings.count) == [1, 6, 12, 18, 20, 24]
    idx, wt = ring_weights(rings, dirs)
    assert np.allclose(wt.sum(1), 1)
    hit = np.zeros(len(dirs))
    for j in range(4):
        hit[idx[np.arange(len(dirs)), j] == np.arange(len(dirs))] += wt[idx[:, j] ==
                                                                        np.arange(len(dirs)), j]
    np.testing.assert_allclose(hit, 1, atol=1e-5)
    with pytest.raises(RingError, match="evenly spaced"):
        direction_rings(np.concatenate([dirs[:7], spherical([0.5], [0.1]),
                                        spherical([0.5], [1.0])]))


def test_chi2_cosine_sampling(tables, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)          # a failing run writes chi2_data.py to the cwd
    from mitsuba.chi2 import ChiSquareTest, SphericalDomain
    bsdf = _bsdf(tables["k4"])
    view = [0.48, -0.3, 0.8238]

    def sample(s, *args):
        # zero-weight samples count too (DESIGN.md: the stock adapter drops them)
        bs, _ = bsdf.sample(CTX, _si(np.full((dr.width(s), 2), 0.3), np.repeat([view],
                            dr.width(s), 0)), s[0], mi.Point2f(s[1], s[2]))
        return bs.wo

    def pdf(wo, *args):
        return bsdf.pdf(CTX, _si(np.full((dr.width(wo), 2), 0.3),
                                 np.repeat([view], dr.width(wo), 0)), wo)

    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=3, sample_count=200_000, res=32, ires=8)
    assert test.run(), test.messages


@pytest.mark.parametrize("ctx", [CTX, IMPORTANCE], ids=["radiance", "importance"])
def test_sample_weight_is_eval_over_pdf(tables, ctx):
    bsdf = _bsdf(tables["k4"])
    rng = np.random.default_rng(2)
    n = 500
    view = spherical(np.arccos(rng.uniform(0.1, 1, n)), rng.uniform(-np.pi, np.pi, n))
    si = _si(rng.random((n, 2)), view)
    s2 = mi.Point2f(rng.random(n).astype(np.float32), rng.random(n).astype(np.float32))
    bs, weight = bsdf.sample(ctx, si, mi.Float(0.5), s2)
    value, pdf = bsdf.eval_pdf(ctx, si, bs.wo)
    ok = np.array(pdf) > 1e-3
    np.testing.assert_allclose(np.array(weight).T[ok] * np.array(pdf)[ok, None],
                               np.array(value).T[ok], rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(np.array(pdf), np.array(bs.pdf), rtol=1e-5)


@pytest.fixture(scope="module")
def lit_table(tmp_path_factory):
    """The full table of ``bumps`` at 16 x 16 texels: cast shadows and parallax, so
    the two directions of a pair are not interchangeable."""
    d = tmp_path_factory.mktemp("lit")
    data = _generate(d / "bumps", distribution="ubo2003", directions=6561, test_fraction=0,
                     resolution=16)
    return btf_table.save(btf_table.full_table(data), d / "full.npz")


def _table_material(path):
    return {"type": "btftable", "filename": str(path),
            "to_uv": mi.ScalarTransform4f().scale([1.0, 1.0, 1.0])}


def test_ptracer_agrees_with_path(lit_table):
    control = transport.compare(*transport.render_pair(transport.DIFFUSE, 64, 256))
    result = transport.compare(*transport.render_pair(_table_material(lit_table), 64, 256))
    assert transport.agrees(result, control), f"btftable: {result}; control: {control}"


def test_the_transport_check_catches_a_mode_mix_up(lit_table, monkeypatch):
    from neubtf_mi.render import bsdf as neubtf_bsdf
    radiance_only = neubtf_bsdf.btf_directions
    monkeypatch.setattr(btftable, "btf_directions",
                        lambda si, wo, mode=None: radiance_only(si, wo))
    control = transport.compare(*transport.render_pair(transport.DIFFUSE, 64, 256))
    result = transport.compare(*transport.render_pair(_table_material(lit_table), 64, 256))
    assert not transport.agrees(result, control), f"btftable: {result}; control: {control}"


def test_renders_from_xml_in_symbolic_and_wavefront_mode_alike(tables, tmp_path):
    from neubtf_mi.render.driver import render
    xml = f"""<scene version="3.0.0">
        <integrator type="path"><integer name="max_depth" value="3"/></integrator>
        <sensor type="perspective">
            <transform name="to_world"><lookat origin="0,-2,2" target="0,0,0" up="0,0,1"/></transform>
            <film type="hdrfilm"><integer name="width" value="24"/><integer name="height" value="24"/></film>
        </sensor>
        <emitter type="constant"><rgb name="radiance" value="1"/></emitter>
        <shape type="rectangle">
            <bsdf type="btftable">
                <string name="filename" value="{tables['k4']}"/>
                <transform name="to_uv"><scale x="3" y="3"/></transform>
            </bsdf>
        </shape>
    </scene>"""
    scene = mi.load_string(xml)
    symbolic = np.array(mi.render(scene, spp=16, seed=3))
    with dr.scoped_set_flag(dr.JitFlag.SymbolicCalls, False), \
            dr.scoped_set_flag(dr.JitFlag.SymbolicLoops, False):
        wavefront = np.array(mi.render(scene, spp=16, seed=3))
    assert np.all(np.isfinite(symbolic)) and symbolic.mean() > 0.02
    np.testing.assert_allclose(symbolic, wavefront, rtol=1e-3, atol=1e-4)
    # and under the project's integrator (its eval_pdf_sample dispatch reaches the plugin)
    ours, _ = render(mi.load_string(xml.replace('"path"', '"neubtf_path"')), spp=64, seed=5)
    reference = np.array(mi.render(scene, spp=256, seed=6))
    assert np.array(ours).mean() == pytest.approx(reference.mean(), rel=0.03)


# ----------------------------------------------------------------------------- hostile

def test_hostile_directions_and_uv_give_zeros_never_nan(tables):
    bsdf = _bsdf(tables["k4"])
    nan = [np.nan, 0, 1]
    up, below = [0, 0, 1], [0.6, 0, -0.8]
    cases = [(nan, up), (up, nan), (below, up), (up, below), ([1, 0, 0], up), (up, [0, 0, 0])]
    wi = np.array([c[0] for c in cases], np.float32)
    wo = np.array([c[1] for c in cases], np.float32)
    uv = np.full((len(cases), 2), 0.3)
    for ctx in (CTX, IMPORTANCE):
        value = _eval(bsdf, uv, wi, wo, ctx)
        assert np.all(value == 0), value
        pdf = np.array(bsdf.pdf(ctx, _si(uv, wi), _vec(wo)))
        assert np.all(np.isfinite(pdf)) and np.all(pdf[[0, 2, 3, 4]] == 0)
        bs, weight = bsdf.sample(ctx, _si(uv, wi), mi.Float(0.5), mi.Point2f(0.3, 0.7))
        weight = np.array(weight)
        assert np.all(np.isfinite(weight)) and np.all(weight[:, [0, 2, 4]] == 0)
    # non-finite or huge uv: finite values
    bad_uv = np.array([[np.nan, 0.5], [np.inf, 0.5], [1e30, -1e30]], np.float32)
    value = _eval(bsdf, bad_uv, np.repeat([up], 3, 0), np.repeat([up], 3, 0))
    assert np.all(np.isfinite(value))


def test_bad_files_are_one_line_errors(tables, tmp_path):
    good = tables["k4"]
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    inconsistent = tmp_path / "inconsistent.npz"
    arrays = dict(np.load(good))
    arrays["spatial"] = arrays["spatial"][:-1]
    np.savez(inconsistent, **arrays)
    weights = tmp_path / "weights.npz"
    from neubtf_mi.model import NeuralBTF, poster_config
    from neubtf_mi.model import weights as weights_io
    weights_io.save(NeuralBTF.create(poster_config(4, resolution=8, hidden=8)), weights)
    for path, needle in ((tmp_path / "absent.npz", "not found"),
                         (truncated, "truncated.npz"),
                         (inconsistent, "'spatial' has shape"),
                         (weights, "expected 'neubtf-btftable'")):
        with pytest.raises((btf_table.TableError, FileNotFoundError)) as info:
            btftable.BTFTable(_props(path))
        assert needle in str(info.value) and len(str(info.value).splitlines()) == 1, \
            str(info.value)
        with pytest.raises(Exception, match=needle):       # Mitsuba wraps it
            _bsdf(path)
    with pytest.raises(Exception, match="'filename' parameter"):
        mi.load_dict({"type": "btftable"})
    # No half-built instance is left registered: a symbolic call over BSDFs traces
    # every registered instance, so one would break any later render.
    image = mi.render(transport.lit_plane(transport.DIFFUSE, "path", res=8), spp=2)
    assert np.all(np.isfinite(np.array(image)))


def test_a_converted_ubo_file_is_a_full_table(tmp_path):
    """A UBO2014-layout DFMF file (tests/ubo_writer.py; views and lights on rings, YUV
    colour model) -> convert-ubo with every pair -> factorise: the table is the file's
    ABRDF, and the plugin returns the converted data at its pairs."""
    import ubo_writer
    from neubtf_mi.data import ubo_convert

    def ring_angles(offset):
        rings = ((0.0, 1), (25.0, 6), (55.0, 8))
        return np.array([(np.radians(t), np.radians(offset) + 2 * np.pi * i / n if n > 1 else 0.0)
                         for t, n in rings for i in range(n)])
    views, lights = ring_angles(10.0), ring_angles(-20.0)
    nv, nl, h, w = len(views), len(lights), 3, 4
    rng = np.random.default_rng(7)
    abrdf = rng.uniform(0.05, 0.8, (nv, nl, h, w, 3))
    enc = ubo_writer.decorrelate(abrdf, 1)
    factors = [ubo_writer.factorize(enc[..., c].reshape(nv * nl, h * w)) for c in range(3)]
    ubo_writer.write_btf(tmp_path / "m.btf", fmt="DFMF", view_angles=views, light_angles=lights,
                         width=w, height=h, factors=factors, color_model=1, scalar_size=4)
    data = tmp_path / "data"
    ubo_convert.convert(tmp_path / "m.btf", data, dtype="float32")
    table = btf_table.full_table(data)
    assert (len(table.lights), len(table.views), table.rank_bound) == (nl, nv, h * w)
    lv = [int(np.argmin(np.abs(table.lights - l).sum(1))) for l in
          np.asarray(spherical(lights[:, 0], lights[:, 1]))]
    vv = [int(np.argmin(np.abs(table.views - v).sum(1))) for v in
          np.asarray(spherical(views[:, 0], views[:, 1]))]
    rows = np.array(lv)[None, :] * nv + np.array(vv)[:, None]          # [view, light]
    np.testing.assert_allclose(table.rho[rows.ravel()], abrdf.reshape(nv * nl, h * w, 3),
                               rtol=1e-4, atol=1e-5)
    path = btf_table.save(btf_table.factorise(table, h * w), tmp_path / "t.npz")
    ds = load_dataset(data)
    texels = np.arange(h * w)
    for n in (0, 17, len(ds) - 1):
        got = _eval(_bsdf(path), _texel_centres(texels, h, w),
                    np.repeat(ds.wo[n:n + 1], h * w, 0), np.repeat(ds.wi[n:n + 1], h * w, 0))
        np.testing.assert_allclose(got, np.asarray(ds.rgb[n]).reshape(-1, 3), rtol=1e-4,
                                   atol=1e-6)
