"""Level of detail from a uv footprint: ``lod = log2(footprint in finest texels) + bias``.

An integrator that tracks footprints (``neubtf_path``) hands the BSDF two
conjugate diameters of the pixel's uv ellipse in ``si.duv_dx`` and
``si.duv_dy`` (Mitsuba's stock integrators leave both zero). With ``M`` the
2 × 2 matrix of those columns, mapped by the material's ``to_uv`` and scaled to
texels of the finest level, the ellipse's full axes are the singular values
``s1 >= s2`` of ``M``:

* ``major`` = ``s1``: covers the whole footprint; blurs along the minor axis;
* ``minor`` = ``s2``: keeps the minor axis sharp; aliases along the major one;
* ``mean``  = ``sqrt(s1 s2) = sqrt(|det M|)``: the circle of the same area.

One lookup level serves both axes (the pyramid is isotropic), so the axis is a
trade-off; ``benchmarks/bench_lod.py`` measures it on a far grazing plane and
:data:`DEFAULT_AXIS` is the measured choice (docs/rendering.md).

The level is clamped to the range the material was trained on
(``NeuralBTF.lod_range``): a lookup never lands on a level the data never
showed it. Zero partials (a stock integrator, a camera on the surface, a
degenerate parameterisation) mean "no footprint": the level is then ``bias``
alone, clamped the same way, which is the constant-``lod`` behaviour.
"""

from __future__ import annotations

import drjit as dr

LOD_AXES = ("minor", "mean", "major")
DEFAULT_AXIS = "mean"


def footprint_texels(duv_a, duv_b, to_uv, resolution: int, axis: str):
    """The footprint's size along ``axis``, in texels of a ``resolution``² level.

    ``to_uv`` is ``None`` or the BSDF's :class:`~neubtf_mi.render.uv_transform.UVTransform`;
    only its linear part acts on the diameters.
    """
    if to_uv is not None:
        duv_a, duv_b = to_uv.vector(duv_a), to_uv.vector(duv_b)
    det = dr.abs(dr.fma(duv_a.x, duv_b.y, -duv_a.y * duv_b.x)) * (resolution * resolution)
    if axis == "mean":
        return dr.sqrt(det)
    # s1^2, s2^2 are the eigenvalues of M^T M: trace S, determinant det^2.
    s = (dr.squared_norm(duv_a) + dr.squared_norm(duv_b)) * (resolution * resolution)
    s1 = dr.sqrt(0.5 * (s + dr.sqrt(dr.maximum(dr.fma(s, s, -4.0 * det * det), 0.0))))
    if axis == "major":
        return s1
    # s2 = det / s1 rather than the difference formula, which cancels badly
    # for strongly anisotropic footprints.
    return dr.select(s1 > 0, det / dr.select(s1 > 0, s1, 1.0), 0.0)


def _known_zero(x) -> bool:
    """Whether every lane of ``x`` is 0, known without running anything: a Dr.Jit
    literal (one value for all lanes, not a computed array) equal to 0, or a
    Python 0 (scalar variants)."""
    if isinstance(x, (int, float)):
        return x == 0
    return x.state == dr.VarState.Literal and x[0] == 0


def footprint_lod(si, to_uv, resolution: int, axis: str, bias: float, lod_range):
    """Level of detail at ``si``: a ``Float`` per query; see the module doc.

    A Python float where the partials are literal zeros (no footprint, known
    while tracing), so the lookup resolves its levels at trace time.

    Always finite: ``log2(0) = -inf`` and overflowing footprints clamp to the
    range's ends, NaN falls back to ``bias``.
    """
    lo, hi = lod_range
    if all(_known_zero(c) for c in (si.duv_dx.x, si.duv_dx.y, si.duv_dy.x, si.duv_dy.y)):
        # No footprint, known while tracing: Mitsuba's path and prb leave the
        # partials as the literal zeros SurfaceInteraction starts with, in both
        # of Dr.Jit's modes (seen). The level is then a Python float, which the
        # pyramid resolves at trace time (no per-query level code): the same
        # value as the select below gives every lane. Inside a symbolic call the
        # per-query lookup costs more than evaluated (experiments/symbolic-mode).
        return min(max(float(bias), lo), hi)
    has = dr.any((si.duv_dx != 0) | (si.duv_dy != 0))
    texels = footprint_texels(si.duv_dx, si.duv_dy, to_uv, resolution, axis)
    lod = dr.select(has, dr.log2(texels) + bias, bias)
    lod = dr.select(dr.isnan(lod), bias, lod)
    return dr.clip(lod, lo, hi)
