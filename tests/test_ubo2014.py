"""UBO2014 ``.btf`` reader: layout, decoding, directions, radiometry, errors, conversion.

Real UBO2014 files cannot be downloaded here, so small files are written in the
documented layout - two of them byte by byte in this file, independently of
``write_btf`` - and decoded values are checked against a reference decoder written
out loop by loop from the format description (``docs/ubo2014.md``).
"""

from __future__ import annotations

import argparse
import math
import struct

import numpy as np
import pytest

import ubo_writer
from neubtf_mi.data import ubo2014 as ubo
from neubtf_mi.data import ubo_convert as conv

NV, NL, H, W = 3, 4, 5, 6           # small: 3 views x 4 lights, 6 x 5 texels
M_YUV = np.array([[1.0, 0.0, 1.13983], [1.0, -0.39465, -0.5806], [1.0, 2.03211, 0.0]])
EPS = 1e-5


def _angles(n, offset=0.0):
    """n directions: theta in [0, 70] deg, phi spread; radians as stored."""
    t = np.deg2rad(np.linspace(0.0, 70.0, n))
    p = np.deg2rad(np.linspace(0.0, 300.0, n) + offset)
    return np.stack([t, p], axis=1)


VIEWS, LIGHTS = _angles(NV, 10.0), _angles(NL, 40.0)


def _half(x):
    return np.asarray(x, np.float64).astype(np.float16).astype(np.float64)


def _meta_block(version, cosine, names, xml=b"<x/>"):
    body = struct.pack("<I", version) + b"setup".ljust(80, b"\0") + b"cam".ljust(80, b"\0") \
        + b"led".ljust(80, b"\0") + struct.pack("<4f", 12.5, 1, 1, 1)
    if version > 1:
        body += struct.pack("<I", cosine)
    if version > 2:
        body += struct.pack("<I", len(xml)) + xml
    if version > 3:
        body += struct.pack("<I", len(names)) + b"".join(
            struct.pack("<I", len(n)) + n.encode() for n in names)
    return struct.pack("<I", 4 + len(body)) + body


def _sampling_block():
    out = struct.pack("<I", NV)
    for v in range(NV):
        out += struct.pack("<2f", *VIEWS[v]) + struct.pack("<I", NL)
        out += b"".join(struct.pack("<2f", *LIGHTS[l]) for l in range(NL))
    return out + struct.pack("<II", W, H)


def _handmade_dfmf(path, U, SxV, *, model=11, cosine=0):
    """Byte-by-byte '!DFMF08FCR' with half floats (layout of btflib read_ubo_dfmf.m)."""
    b = b"!DFMF08FCR" + _meta_block(4, cosine, ["Y", "U", "V"]) + _sampling_block()
    b += struct.pack("<I", 0)                                     # no rotations
    b += struct.pack("<Ii3f9f", max(u.shape[1] for u in U), model, 0, 0, 0, *np.eye(3).ravel())
    for u, v in zip(U, SxV):
        k = u.shape[1]
        b += struct.pack("<BIII", 2, k, u.shape[0], v.shape[0])
        b += np.arange(k, 0, -1).astype("<f2").tobytes()          # singular values (unused)
        b += u.astype("<f2").tobytes() + v.astype("<f2").tobytes()  # row major
    path.write_bytes(b)
    return b


def _handmade_fmf06(path, U, SxV):
    """Byte-by-byte '!FMF06FC', meta version 1 (no cosine flag, xml, names), floats."""
    b = b"!FMF06FC" + _meta_block(1, 0, []) + _sampling_block()
    k = U.shape[1]
    b += struct.pack("<IBIII", k, 4, k, U.shape[0], SxV.shape[0])
    b += np.ones(k, "<f4").tobytes() + U.astype("<f4").tobytes() + SxV.astype("<f4").tobytes()
    path.write_bytes(b)
    return b


def _ref_dfmf_raw(U, SxV, v, l, y, x):
    """Stored channel values, loop by loop: lv = v * NL + l, xy = y * W + x."""
    lv, xy = v * NL + l, y * W + x
    return np.array([sum(U[c][lv, k] * SxV[c][xy, k] for k in range(U[c].shape[1]))
                     for c in range(3)])


def _ref_model11(raw):
    yy = math.exp(raw[0]) - EPS
    yuv = np.array([yy, raw[1] * (yy + EPS), raw[2] * (yy + EPS)])
    return M_YUV @ yuv


def _rand_factors(rng, k=(3, 2, 2), scale=(0.3, 0.2, 0.2)):
    U = [_half(rng.normal(0, s, (NV * NL, kk))) for kk, s in zip(k, scale)]
    SxV = [_half(rng.normal(0, 1, (H * W, kk))) for kk in k]
    return U, SxV


# ----------------------------------------------------------------------------- layout

def test_handmade_dfmf_half_colour_model_11(tmp_path):
    rng = np.random.default_rng(1)
    U, SxV = _rand_factors(rng)
    U[0][:, 0] = _half(U[0][:, 0] - 1.5)        # Y' = log(Y): keeps Y around 0.2
    p = tmp_path / "hand.btf"
    _handmade_dfmf(p, U, SxV)
    btf = ubo.read_btf(p)
    assert (btf.format, btf.signature, btf.color_model) == ("DFMF", "!DFMF08FCR", 11)
    assert (btf.num_views, btf.num_lights, btf.height, btf.width) == (NV, NL, H, W)
    assert btf.meta["channel_names"] == ["Y", "U", "V"] and btf.meta["xml"] == "<x/>"
    assert btf.meta["measurement_setup"] == "setup" and btf.meta["ppmm"] == 12.5
    assert btf.factors[0].U.dtype == np.float16
    for v, l in [(0, 0), (2, 3), (1, 2)]:
        img = btf.image(v, l)
        assert img.shape == (H, W, 3) and img.dtype == np.float32
        for y, x in [(0, 0), (4, 5), (2, 1), (0, 5), (4, 0)]:
            want = _ref_model11(_ref_dfmf_raw(U, SxV, v, l, y, x))
            np.testing.assert_allclose(img[y, x], want, rtol=2e-5, atol=2e-6)


def test_handmade_fmf06_channels_stacked_in_rows(tmp_path):
    rng = np.random.default_rng(2)
    k = 3
    U = rng.normal(size=(3 * NV * NL, k)).astype(np.float32)
    SxV = rng.normal(size=(H * W, k)).astype(np.float32)
    p = tmp_path / "fmf.btf"
    _handmade_fmf06(p, U, SxV)
    btf = ubo.read_btf(p)
    assert (btf.format, btf.signature, btf.cosine_flag) == ("FMF", "!FMF06FC", False)
    assert btf.meta["channel_names"] == ["R", "G", "B"]
    imgs = btf.texels([0, 2, 1], [3, 1, 0])
    for n, (v, l) in enumerate([(0, 3), (2, 1), (1, 0)]):
        for y, x in [(0, 0), (3, 4), (4, 5)]:
            for c in range(3):
                row = (v * NL + l) * 3 + c          # btf.hh: lv * ChannelCount + c
                want = float(U[row] @ SxV[y * W + x])
                assert imgs[n, y, x, c] == pytest.approx(want, rel=1e-5, abs=1e-5)


def test_writer_matches_handmade_bytes(tmp_path):
    rng = np.random.default_rng(3)
    U, SxV = _rand_factors(rng)
    hand = _handmade_dfmf(tmp_path / "a.btf", U, SxV)
    ks = [u.shape[1] for u in U]
    ubo_writer.write_btf(tmp_path / "b.btf", fmt="DFMF", view_angles=VIEWS, light_angles=LIGHTS,
                  width=W, height=H, color_model=11, channel_names=["Y", "U", "V"], xml="<x/>",
                  factors=[(np.arange(k, 0, -1), u, v) for k, u, v in zip(ks, U, SxV)],
                  rotations=[], measurement_setup="setup", image_sensor="cam",
                  light_source="led", ppmm=12.5)
    assert (tmp_path / "b.btf").read_bytes() == hand


# ----------------------------------------------------------------------------- colour

@pytest.mark.parametrize("model", [0, 1, 3, 4, 9, 11, 12])
def test_colour_roundtrip_from_known_rgb(tmp_path, model):
    """Known RGB tensor -> decorrelate -> exact SVD -> file (float32) -> read == tensor."""
    rng = np.random.default_rng(10 + model)
    rgb = rng.uniform(0.02, 0.9, (NV, NL, H, W, 3))
    mean, mat = np.array([0.3, 0.2, 0.1]), np.array([[0.6, 0.5, 0.4], [0.1, -0.7, 0.2],
                                                     [0.3, 0.1, -0.8]])
    enc = ubo_writer.decorrelate(rgb, model, color_mean=mean, color_matrix=mat)
    factors = [ubo_writer.factorize(enc[..., c].reshape(NV * NL, H * W)) for c in range(3)]
    p = tmp_path / f"m{model}.btf"
    ubo_writer.write_btf(p, fmt="DFMF", view_angles=VIEWS, light_angles=LIGHTS, width=W, height=H,
                  factors=factors, color_model=model, color_mean=mean, color_matrix=mat,
                  scalar_size=4)
    btf = ubo.read_btf(p)
    got = btf.texels(np.repeat(np.arange(NV), NL), np.tile(np.arange(NL), NV))
    np.testing.assert_allclose(got, rgb.reshape(-1, H, W, 3), rtol=1e-4, atol=1e-5)


def test_inverse_transform_literal_values():
    """Hard-coded numbers for btflib's YUV -> RGB (model 1) and Ylog_UdivY_VdivY (11)."""
    got = ubo.undecorrelate(np.array([0.5, 0.1, -0.2]), 1)
    np.testing.assert_allclose(got, [0.5 - 0.2 * 1.13983, 0.5 - 0.039465 + 0.11612,
                                     0.5 + 0.203211], rtol=1e-6)
    y = math.exp(-1.0) - 1e-5
    got = ubo.undecorrelate(np.array([-1.0, 0.5, 0.25]), 11)
    u, v = 0.5 * (y + 1e-5), 0.25 * (y + 1e-5)
    np.testing.assert_allclose(got, [y + 1.13983 * v, y - 0.39465 * u - 0.5806 * v,
                                     y + 2.03211 * u], rtol=1e-5)
    with pytest.raises(NotImplementedError, match="colour model 2"):
        ubo.undecorrelate(np.zeros(3), 2)


def test_channel_order_rgb_and_named_bgr(tmp_path):
    z = np.zeros((NV * NL, 1))
    one_u, one_v = np.ones((NV * NL, 1)), np.full((H * W, 1), 0.25)
    factors = [(None, one_u, one_v), (None, z, one_v), (None, 2 * one_u, one_v)]
    kw = dict(fmt="DFMF", view_angles=VIEWS, light_angles=LIGHTS, width=W, height=H,
              factors=factors)
    ubo_writer.write_btf(tmp_path / "rgb.btf", **kw)
    img = ubo.read_btf(tmp_path / "rgb.btf").image(1, 1)
    np.testing.assert_allclose(img[2, 3], [0.25, 0.0, 0.5])          # file order = R, G, B
    ubo_writer.write_btf(tmp_path / "bgr.btf", channel_names=["B", "G", "R"], **kw)
    img = ubo.read_btf(tmp_path / "bgr.btf").image(1, 1)
    np.testing.assert_allclose(img[2, 3], [0.5, 0.0, 0.25])          # reordered by name


def test_texel_order_x_fastest_and_transposed_matrices(tmp_path):
    """xy = y * W + x, lv = v * NL + l; the transposed arrangement decodes the same."""
    lv = np.arange(NV * NL, dtype=float)[:, None]
    xy = np.arange(H * W, dtype=float)[:, None]
    f_abrdf = [(None, lv, xy)] * 3                    # value = lv * xy
    f_image = [(None, xy, lv)] * 3                    # U: texels, SxV: directions
    kw = dict(fmt="DFMF", view_angles=VIEWS, light_angles=LIGHTS, width=W, height=H,
              scalar_size=8)
    ubo_writer.write_btf(tmp_path / "a.btf", factors=f_abrdf, **kw)
    ubo_writer.write_btf(tmp_path / "b.btf", factors=f_image, **kw)
    a, b = ubo.read_btf(tmp_path / "a.btf"), ubo.read_btf(tmp_path / "b.btf")
    assert (a.orientation, b.orientation) == ("abrdf", "image")
    img = a.image(2, 1)
    yy, xx = np.mgrid[0:H, 0:W]
    np.testing.assert_array_equal(img[..., 1], (2 * NL + 1) * (yy * W + xx))
    np.testing.assert_array_equal(b.image(2, 1), img)


def test_fmf12_extended_header_height_map_and_log_range(tmp_path):
    rng = np.random.default_rng(4)
    logv = rng.uniform(-3, 0, (NV, NL, 3, H * W))                    # log-encoded values
    mat = logv.reshape(NV * NL * 3, H * W)                           # rows: lv * 3 + c
    S, U, SxV = ubo_writer.factorize(mat)
    hm = rng.uniform(0, 1, (H, W))
    p = tmp_path / "fmf12.btf"
    ubo_writer.write_btf(p, fmt="FMF", view_angles=VIEWS, light_angles=LIGHTS, width=W, height=H,
                  factors=[(S, U, SxV)], scalar_size=4, dynamic_range_reduction=1,
                  height_map=hm, rotations=np.eye(3)[None])
    btf = ubo.read_btf(p)
    assert btf.signature == "!FMF12FCER" and btf.dynamic_range_reduction == 1
    np.testing.assert_allclose(btf.height_map, hm, atol=1e-3)
    np.testing.assert_array_equal(btf.rotations, np.eye(3)[None])
    got = btf.image(1, 2)
    want = np.exp(logv[1, 2].T.reshape(H, W, 3)) - EPS
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)


def test_half_precision_storage_close(tmp_path):
    rng = np.random.default_rng(5)
    rgb = rng.uniform(0.05, 0.8, (NV, NL, H, W, 3))
    enc = ubo_writer.decorrelate(rgb, 11)
    factors = [ubo_writer.factorize(enc[..., c].reshape(NV * NL, H * W)) for c in range(3)]
    p = tmp_path / "half.btf"
    ubo_writer.write_btf(p, fmt="DFMF", view_angles=VIEWS, light_angles=LIGHTS, width=W, height=H,
                  factors=factors, color_model=11, scalar_size=2)
    got = ubo.read_btf(p).image(2, 3)
    np.testing.assert_allclose(got, rgb[2, 3], rtol=0.05, atol=0.01)


# ----------------------------------------------------------------------------- directions

def test_direction_vectors_from_angles(tmp_path):
    va = np.array([[0.0, 0.0], [math.pi / 2, 0.0], [math.pi / 3, math.pi / 2]])
    la = np.array([[math.pi / 4, math.pi], [math.pi / 6, -math.pi / 2]])
    ubo_writer.write_btf(tmp_path / "d.btf", fmt="DFMF", view_angles=va, light_angles=la, width=2,
                  height=1, factors=[(None, np.ones((6, 1)), np.ones((2, 1)))] * 3)
    btf = ubo.read_btf(tmp_path / "d.btf")
    s3 = math.sqrt(3) / 2
    np.testing.assert_allclose(btf.views, [[0, 0, 1], [1, 0, 0], [0, s3, 0.5]], atol=1e-6)
    r2 = math.sqrt(0.5)
    np.testing.assert_allclose(btf.lights, [[-r2, 0, r2], [0, -0.5, s3]], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(btf.views, axis=1), 1, atol=1e-6)
    np.testing.assert_allclose(btf.view_angles, va, atol=1e-7)


def test_dome1_sampling():
    a = ubo.ubo_dome1_angles()
    assert a.shape == (151, 2)
    deg = np.rad2deg(a)
    rings, counts = np.unique(np.round(deg[:, 0], 3), return_counts=True)
    np.testing.assert_allclose(rings, [0, 11, 23.5, 30, 37.5, 45, 52.5, 60, 67.5, 75])
    np.testing.assert_array_equal(counts, [1, 6, 12, 12, 12, 18, 18, 24, 24, 24])
    assert deg[1, 1] == pytest.approx(15.0) and np.all(np.abs(deg[:, 1]) <= 180)


def test_degree_angles_rejected_unless_asked(tmp_path):
    va = np.rad2deg(VIEWS)
    ubo_writer.write_btf(tmp_path / "deg.btf", fmt="DFMF", view_angles=va, light_angles=np.rad2deg(LIGHTS),
                  width=W, height=H, factors=[(None, np.ones((NV * NL, 1)),
                                               np.ones((H * W, 1)))] * 3)
    with pytest.raises(ubo.BTFFormatError, match="deg.btf.*radians"):
        ubo.read_btf(tmp_path / "deg.btf")
    btf = ubo.read_btf(tmp_path / "deg.btf", angle_unit="deg")
    np.testing.assert_allclose(btf.view_angles, VIEWS, atol=1e-6)


# ----------------------------------------------------------------------------- radiometry

@pytest.mark.parametrize("cosine_flag", [False, True])
def test_radiometry_lambertian(tmp_path, cosine_flag):
    """ABRDF a/pi (a BRDF): our value is a cos(theta_i)/pi whether or not the file has cos."""
    a = np.array([0.8, 0.5, 0.2])
    cos_l = np.cos(LIGHTS[:, 0])
    col = np.tile(cos_l if cosine_flag else np.ones(NL), NV)[:, None]   # lv = v * NL + l
    factors = [(None, col * a[c] / math.pi, np.ones((H * W, 1))) for c in range(3)]
    p = tmp_path / "lamb.btf"
    ubo_writer.write_btf(p, fmt="DFMF", view_angles=VIEWS, light_angles=LIGHTS, width=W, height=H,
                  factors=factors, scalar_size=4, cosine_flag=cosine_flag)
    btf = ubo.read_btf(p)
    assert btf.cosine_flag is cosine_flag
    v, l = np.repeat(np.arange(NV), NL), np.tile(np.arange(NL), NV)
    want = (a[None, :] * cos_l[l][:, None] / math.pi)[:, None, None, :]
    np.testing.assert_allclose(btf.radiance(v, l), np.broadcast_to(want, (len(v), H, W, 3)),
                               rtol=1e-5)
    np.testing.assert_allclose(btf.radiance(v, l, scale=2.0), 2 * np.broadcast_to(
        want, (len(v), H, W, 3)), rtol=1e-5)
    np.testing.assert_allclose(btf.abrdf(v, l)[:, 0, 0], np.broadcast_to(a / math.pi,
                                                                           (len(v), 3)), rtol=1e-5)
    assert cos_l[-1] < 0.5          # the test has a grazing light, so cos matters


# ----------------------------------------------------------------------------- errors

def _good_file(tmp_path):
    rng = np.random.default_rng(6)
    U, SxV = _rand_factors(rng)
    p = tmp_path / "good.btf"
    return p, _handmade_dfmf(p, U, SxV)


def test_wrong_signature(tmp_path):
    p, data = _good_file(tmp_path)
    bad = tmp_path / "bad_sig.btf"
    bad.write_bytes(b"!XYZW08FC" + data[9:])
    with pytest.raises(ubo.BTFFormatError, match=r"bad_sig\.btf.*unknown signature"):
        ubo.read_btf(bad)
    bad.write_bytes(b"")
    with pytest.raises(ubo.BTFFormatError, match="bad_sig.btf"):
        ubo.read_btf(bad)
    with pytest.raises(FileNotFoundError, match="nope.btf"):
        ubo.read_btf(tmp_path / "nope.btf")


@pytest.mark.parametrize("keep", [12, 300, 0.5, -1])
def test_truncated_file(tmp_path, keep):
    p, data = _good_file(tmp_path)
    n = int(len(data) * keep) if isinstance(keep, float) else keep % len(data)
    cut = tmp_path / "cut.btf"
    cut.write_bytes(data[:n])
    with pytest.raises(ubo.BTFFormatError, match=r"cut\.btf: truncated file"):
        ubo.read_btf(cut)


def test_inconsistent_sizes(tmp_path):
    p, data = _good_file(tmp_path)
    extra = tmp_path / "extra.btf"
    extra.write_bytes(data + b"\0\0")
    with pytest.raises(ubo.BTFFormatError, match=r"extra\.btf: inconsistent sizes.*2 unexpected"):
        ubo.read_btf(extra)
    wrong = tmp_path / "rows.btf"                                 # U rows != views x lights
    ubo_writer.write_btf(wrong, fmt="DFMF", view_angles=VIEWS, light_angles=LIGHTS, width=W, height=H,
                  factors=[(None, np.ones((NV * NL - 1, 1)), np.ones((H * W, 1)))] * 3)
    with pytest.raises(ubo.BTFFormatError, match=r"rows\.btf: inconsistent sizes.*11 x 30"):
        ubo.read_btf(wrong)
    meta = tmp_path / "meta.btf"                                  # meta block size field off by 4
    size = struct.unpack_from("<I", data, 10)[0]
    meta.write_bytes(data[:10] + struct.pack("<I", size + 4) + data[14:])
    with pytest.raises(ubo.BTFFormatError, match=r"meta\.btf: inconsistent sizes: meta data"):
        ubo.read_btf(meta)


def test_index_errors(tmp_path):
    p, _ = _good_file(tmp_path)
    btf = ubo.read_btf(p)
    with pytest.raises(IndexError, match="view index"):
        btf.image(NV, 0)
    with pytest.raises(IndexError, match="light index"):
        btf.texels([0], [-1])


# ----------------------------------------------------------------------------- conversion

def _lambert_file(tmp_path, name="mat.btf"):
    rng = np.random.default_rng(7)
    alb = rng.uniform(0.1, 0.9, (H * W, 3))
    factors = [(None, np.ones((NV * NL, 1)) / math.pi, alb[:, c:c + 1]) for c in range(3)]
    p = tmp_path / name
    ubo_writer.write_btf(p, fmt="DFMF", view_angles=VIEWS, light_angles=LIGHTS, width=W, height=H,
                  factors=factors, scalar_size=4)
    return p, alb.reshape(H, W, 3)


def test_select_pairs():
    allp = conv.select_pairs(NV, NL)
    assert allp.shape == (NV * NL, 2) and tuple(allp[5]) == (1, 1)
    sub = conv.select_pairs(NV, NL, 5, seed=3)
    assert len({tuple(x) for x in sub}) == 5
    np.testing.assert_array_equal(sub, conv.select_pairs(NV, NL, 5, seed=3))
    assert not np.array_equal(sub, conv.select_pairs(NV, NL, 5, seed=4))
    with pytest.raises(ValueError):
        conv.select_pairs(NV, NL, NV * NL + 1)


def test_iter_samples_arrays(tmp_path):
    p, alb = _lambert_file(tmp_path)
    btf = ubo.read_btf(p)
    pairs = conv.select_pairs(NV, NL, 7, seed=1)
    chunks = list(conv.iter_samples(btf, pairs, chunk=3))
    assert [c[0] for c in chunks] == [0, 3, 6]
    rgb = np.concatenate([c[1] for c in chunks])
    wi = np.concatenate([c[2] for c in chunks])
    wo = np.concatenate([c[3] for c in chunks])
    lod = np.concatenate([c[4] for c in chunks])
    np.testing.assert_allclose(wi, ubo.angles_to_vectors(LIGHTS[pairs[:, 1]]), atol=1e-6)
    np.testing.assert_allclose(wo, ubo.angles_to_vectors(VIEWS[pairs[:, 0]]), atol=1e-6)
    assert lod.dtype == np.float32 and not lod.any()
    want = alb[None] * np.cos(LIGHTS[pairs[:, 1], 0])[:, None, None, None] / math.pi
    np.testing.assert_allclose(rgb, want, rtol=1e-5)
    # area downsampling to 2 x 3 averages blocks (H = 5 rows -> 2.5-row footprints)
    small = next(conv.iter_samples(btf, pairs[:1], resolution=(2, 3)))[1][0]
    top = (rgb[0, 0] + rgb[0, 1] + 0.5 * rgb[0, 2]) / 2.5
    np.testing.assert_allclose(small[0, 0], top[0:2].mean(axis=0), rtol=1e-5)
    flipped = next(conv.iter_samples(btf, pairs[:1], flip_rows=True))[1][0]
    np.testing.assert_array_equal(flipped, rgb[0, ::-1])


def test_convert_to_dataset(tmp_path):
    from neubtf_mi.data import dataset
    p, alb = _lambert_file(tmp_path, "leather01_resampled_W400xH400_L151xV151.btf")
    out = tmp_path / "ds"
    meta = conv.convert(p, out, pairs=6, seed=2, dtype="float32")
    ds = dataset.load_dataset(out)
    assert ds.meta["source"] == "UBO2014"
    assert ds.meta["version"] == dataset.FORMAT_VERSION and ds.meta["directions"] == "per image"
    assert ds.meta["file"] == "leather01_resampled_W400xH400_L151xV151.btf"
    assert ds.meta["effects"] == {"parallax": True, "shadows": True, "interreflections": True,
                                  "prefilter": False}
    assert ds.rgb.shape == (6, H, W, 3) and meta["num_pairs"] == 6
    cos_i = ds.wi[:, 2]
    np.testing.assert_allclose(ds.rgb, alb[None] * cos_i[:, None, None, None] / math.pi,
                               rtol=1e-5)
    with pytest.raises(FileExistsError):
        conv.convert(p, out, pairs=2)
    conv.convert(p, out, pairs=2, resolution=3, overwrite=True)
    assert dataset.load_dataset(out).rgb.shape == (2, 3, 3, 3)


def test_cli(tmp_path, capsys):
    from neubtf_mi.cli import convert_ubo as cli_ubo
    p, _ = _lambert_file(tmp_path)
    parser = argparse.ArgumentParser()
    cli_ubo.add_arguments(parser)
    args = parser.parse_args([str(p), "--out", str(tmp_path / "o"), "--pairs", "4",
                              "--resolution", "3", "--seed", "1", "--no-progress"])
    assert cli_ubo.run(args) == 0
    assert (tmp_path / "o" / "meta.json").is_file()
    assert "4 images" in capsys.readouterr().out


# ----------------------------------------------------------------------------- per texel

def _random_btf(tmp_path, fmt, orientation="abrdf", cosine=0):
    """A file whose every (view, light, texel) value differs, in each layout."""
    rng = np.random.default_rng(7)
    logv = rng.uniform(-3, -0.5, (NV, NL, 3, H * W))
    kw = dict(view_angles=VIEWS, light_angles=LIGHTS, width=W, height=H, scalar_size=4,
              cosine_flag=cosine)
    if fmt == "FMF":                      # log-encoded (dynamic-range reduction)
        S, U, SxV = ubo_writer.factorize(logv.reshape(NV * NL * 3, H * W))
        factors, kw["dynamic_range_reduction"] = [(S, U, SxV)], 1
    else:                                 # linear values
        factors = [ubo_writer.factorize(np.exp(logv[:, :, c]).reshape(NV * NL, H * W))
                   for c in range(3)]
    if orientation == "image":
        factors = [(S, SxV, U) for S, U, SxV in factors]
        if fmt == "FMF":
            pytest.skip("the FMF writer has no transposed arrangement")
    p = tmp_path / f"{fmt}_{orientation}.btf"
    ubo_writer.write_btf(p, fmt=fmt, factors=factors, color_model=0, **kw)
    return p


@pytest.mark.parametrize("fmt,orientation,cosine", [("DFMF", "abrdf", 0), ("DFMF", "image", 1),
                                                    ("FMF", "abrdf", 0)])
def test_per_texel_conversion_matches_fixed_pair_decode(tmp_path, fmt, orientation, cosine):
    """Every converted texel equals the whole-image decode of its own pair at that texel,
    downsampled and row-flipped included; held-out images are fixed-pair images."""
    from neubtf_mi.data.dataset import load_dataset
    p = _random_btf(tmp_path, fmt, orientation, cosine)
    btf = ubo.read_btf(p)
    out = tmp_path / "pt"
    conv.convert(p, out, pairs=10, seed=3, dtype="float32", per_texel=True,
                resolution=(5, 3), flip_rows=True, test_fraction=0.2)
    ds = load_dataset(out)
    assert ds.per_texel and ds.meta["version"] == 2 and len(ds) == 10
    assert len(ds.test_indices) == 2 and ds.meta["split"]["by"] == "fixed-pair images"
    views, lights = btf.views.astype(np.float32), btf.lights.astype(np.float32)
    def index(table, d):
        return int(np.argmin(np.linalg.norm(table - d, axis=1)))
    seen = set()
    for n in ds.train_indices:
        for y in range(5):
            for x in range(3):
                v, l = index(views, ds.wo[n, y, x]), index(lights, ds.wi[n, y, x])
                seen.add((v, l))
                whole = btf.radiance([v], [l])[:, ::-1]               # flip_rows
                want = conv.resize_area(whole, 5, 3)[0, y, x]
                np.testing.assert_allclose(ds.rgb[n, y, x], want, rtol=1e-5, atol=1e-7)
    assert len(seen) > 0.8 * NV * NL                       # many pairs, not a few per image
    for n in ds.test_indices:
        wi, wo = ds.image_pair(int(n))
        v, l = index(views, wo), index(lights, wi)
        want = conv.resize_area(btf.radiance([v], [l])[:, ::-1], 5, 3)[0]
        np.testing.assert_allclose(ds.rgb[n], want, rtol=1e-5, atol=1e-7)


def test_per_texel_pair_map_is_stratified_and_errors():
    m = conv.texel_pair_map(12, 50, NV * NL, seed=1)
    assert m.shape == (12, 50) and m.dtype == np.uint16
    # each texel: one pair from each of 12 blocks of the 12 pairs -> all pairs, once each
    assert (np.sort(m, axis=0) == np.arange(12)[:, None]).all()
    with pytest.raises(ValueError, match="per-texel images"):
        conv.texel_pair_map(13, 5, NV * NL)


def test_per_texel_conversion_refuses_fractional_downsampling(tmp_path):
    p = _random_btf(tmp_path, "DFMF")
    with pytest.raises(ValueError, match="divides"):
        conv.convert(p, tmp_path / "x", pairs=4, per_texel=True, resolution=(2, 3))
    assert not (tmp_path / "x").exists()
