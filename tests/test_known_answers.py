"""The known answers (neubtf_mi/evaluate/known_answers.py): their data are the BTF the
module says they are."""

from __future__ import annotations

import numpy as np
import pytest

from neubtf_mi.evaluate.known_answers import (BY_NAME, analytic_btf, facet_tilts,
                                              generate_known_answer)

RESOLUTION = 16          # one period of the facets (FACET_PERIOD texels)


def _relative_error(name: str, tmp_path, inner_only: bool = True) -> float:
    """The stored targets of answer ``name`` (16 training images) against
    :func:`analytic_btf`, on the columns away from the kinks."""
    from neubtf_mi.data.dataset import load_dataset
    from neubtf_mi.train.batches import texel_queries
    ds = load_dataset(generate_known_answer(BY_NAME[name], tmp_path / name,
                                            resolution=RESOLUTION))
    uv, wi, wo, _, rgb = texel_queries(ds, ds.train_indices[:16])
    wi, wo = (a / np.linalg.norm(a, axis=-1, keepdims=True) for a in (wi, wo))
    column = (uv[:, 0] * RESOLUTION).astype(int)
    # the answer without parallax stands for the BTF every facets answer aims at
    exact = analytic_btf(BY_NAME["facets-plastic-0.2-no-parallax"]
                         if name.startswith("facets") else BY_NAME[name], wi, wo, column)
    keep = ~facet_tilts(RESOLUTION)[1][column] if inner_only else slice(None)
    return float(np.sqrt(np.mean((rgb[keep, 0] - exact[keep]) ** 2)) / exact[keep].mean())


def test_facets_without_parallax_are_the_base_bsdf_in_each_facets_frame(tmp_path):
    # Planar facets, constant albedo: no Monte Carlo noise away from the kinks, so the
    # data are the analytic BTF up to their float16 rounding...
    assert _relative_error("facets-plastic-0.2-no-parallax", tmp_path) < 0.005
    # ...and with parallax an oblique view sees other texels' facets (and masking).
    assert _relative_error("facets-plastic-0.2", tmp_path) > 0.1


def test_a_flat_answer_is_the_base_bsdf(tmp_path):
    assert _relative_error("flat-conductor-0.25", tmp_path, inner_only=False) < 0.005


def test_the_facet_tilts_follow_the_triangle_wave():
    tilt, kink = facet_tilts(32)
    height, _, scale = BY_NAME["facets-diffuse"].maps(32)
    # the slope between neighbouring texel centres (patch widths per patch width)
    slope = np.diff(height[0]) * scale * 32
    inner = ~kink[:-1] & ~kink[1:]
    np.testing.assert_allclose(np.degrees(np.arctan(-slope[inner])), tilt[:-1][inner],
                               atol=1e-3)
    assert list(np.flatnonzero(kink[:16])) == [0, 7, 8, 15]


@pytest.mark.parametrize("name", ["facets-plastic-0.2", "facets-plastic-0.2-shadows"])
def test_analytic_btf_refuses_answers_it_does_not_describe(name):
    one = np.array([[0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match=name):
        analytic_btf(BY_NAME[name], one, one, np.array([3]))
