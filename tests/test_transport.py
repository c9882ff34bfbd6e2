"""Both transport modes: Mitsuba's light tracer (``ptracer``, Importance) against
its path tracer (``path``, Radiance) on a non-reciprocal neural material."""

from pathlib import Path

import pytest

from neubtf_mi.render import bsdf
from neubtf_mi.evaluate import transport

ROOT = Path(__file__).resolve().parents[1]
BUMPS = str(ROOT / "scenes" / "materials" / "bumps.npz")   # parallax, masking, cast shadows

SPP_PTRACER, SPP_PATH = 64, 256


@pytest.fixture(scope="module")
def control():
    """The stock ``diffuse`` control in the same scene: the noise floor of the comparison."""
    return transport.compare(*transport.render_pair(transport.DIFFUSE, SPP_PTRACER, SPP_PATH))


def _bumps():
    return transport.compare(*transport.render_pair(transport.neubtf_material(BUMPS),
                                                    SPP_PTRACER, SPP_PATH))


def test_ptracer_agrees_with_path_as_closely_as_diffuse(control):
    result = _bumps()
    assert abs(control.mean_ratio - 1) < 0.03, f"control: {control}"
    assert transport.agrees(result, control), \
        f"bumps: {result}; control: {control}; bound {transport.block_bound(control):.3f}"


@pytest.mark.slow
def test_the_check_catches_a_material_that_ignores_the_mode(control, monkeypatch):
    # The behaviour before issue 14: every call treated as Radiance. If the scene
    # stopped telling the two apart, the test above would prove nothing.
    radiance_only = bsdf.btf_directions
    monkeypatch.setattr(bsdf, "btf_directions", lambda si, wo, mode=None: radiance_only(si, wo))
    result = _bumps()
    assert not transport.agrees(result, control)
    assert result.block_diff > 4 * transport.block_bound(control), f"{result}, control {control}"


def test_block_means_and_compare():
    import numpy as np
    a = np.arange(16 * 16 * 3, dtype=np.float64).reshape(16, 16, 3)
    m = transport.block_means(a, 8)
    assert m.shape == (2, 2, 3)
    assert m[0, 0, 0] == a[:8, :8, 0].mean() and m[1, 0, 2] == a[8:, :8, 2].mean()
    c = transport.compare(2 * a, a)
    assert c.mean_ratio == pytest.approx(2.0) and c.block_diff == pytest.approx(1.0)
    with pytest.raises(ValueError, match="multiple of block"):
        transport.block_means(a[:12], 8)
    with pytest.raises(ValueError, match="black"):
        transport.compare(a, 0 * a)


def test_lit_plane_names_bad_parameters():
    for bad, match in (({"res": 4}, "res"), ({"light": "sun"}, "light"),
                       ({"light_deg": 90}, "light_deg")):
        with pytest.raises(ValueError, match=match):
            transport.lit_plane(transport.DIFFUSE, "path", **bad)
