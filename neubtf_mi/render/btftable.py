"""The ``btftable`` BSDF: a tabulated BTF (full or factorised) as a Mitsuba 3 material.

.. pluginparameters::

 * - filename
   - |string|
   - Path of the table file (``.npz`` written by ``neubtf factorise``, see
     :mod:`neubtf_mi.data.btf_table`), resolved like every Mitsuba file path:
     relative to the scene file's folder, then Mitsuba's file resolver. Mitsuba
     3's XML accepts no custom attributes, so this is a ``<string>`` child, not
     ``<bsdf filename=...>``. (Required)
 * - to_uv
   - |transform|
   - Transform applied to the surface's uv before the lookup, as for Mitsuba's
     ``bitmap`` texture (e.g. ``<transform name="to_uv"><scale x="4" y="4"/>
     </transform>`` tiles the material 4 × 4 times). Default: identity.

The table is a BTF stored on a fixed set of light and view directions (both sets
made of rings of one polar angle and evenly spaced azimuths, as Bonn's UBO2003 and
UBO2014 sets and the generator's ``--distribution ubo2003``), either in full (``L x
V`` images of ``H x W`` texels) or as ``k`` components per decorrelated colour
channel (DFMF, UBO2014's own distribution format). It holds ``rho = B /
cos(theta_light)``.

Lookup of ``rho(uv, light, view)``:

* **directions**: bilinear in (theta, phi) between the rings of each set
  (:mod:`neubtf_mi.data.direction_rings`): four tabulated lights and four tabulated
  views with weights, 16 tabulated pairs, the pair's weight the product of its
  light's and its view's. At a tabulated direction the whole weight is on it; halfway
  between two neighbours of a ring it is half on each. Above the last ring's theta
  the last ring is used alone (constant in theta out to the horizon).
* **texels**: bilinear between the four texel centres around ``uv`` (texel ``(x,
  y)``'s centre at ``((x + 0.5) / W, (y + 0.5) / H)``), periodic with period 1, as
  the neural textures of ``neubtf``.
* factorised: ``yuv = sum_k (angular weights . A[:, k]) (texel weights . T[:, k])``,
  then ``rgb = YUV_TO_RGB yuv``; negative results (the truncation rings) are clipped
  to 0.

Radiometry and transport modes are those of the ``neubtf`` BSDF
(:mod:`neubtf_mi.render.bsdf`): ``eval = rho(light, view) * cos(theta_wo)`` with
``(light, view)`` = ``(wo, si.wi)`` under ``TransportMode.Radiance`` (so ``eval`` is
the table's ``B(light, view)`` itself) and ``(si.wi, wo)`` under ``Importance``
(``ptracer``: the adjoint). ``sample`` draws ``wo`` cosine-weighted on the upper
hemisphere and returns the weight ``pi * rho`` (no division by a cosine); ``pdf``
and ``eval_pdf`` the cosine's density. Both directions must be above the surface
(zero otherwise, and for non-finite directions or uv); use Mitsuba's ``twosided``
for two-sided use. Every method is plain Dr.Jit arithmetic and gathers on the
table's arrays, so it records into Mitsuba's symbolic calls and loops (the default)
and runs in wavefront mode alike. ``traverse`` exposes nothing: the table is data,
not a parameter.

.. code-block:: xml

    <bsdf type="btftable">
        <string name="filename" value="materials/bumps_k8.npz"/>
        <transform name="to_uv"><scale x="4" y="4"/></transform>
    </bsdf>
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np

from ..data import btf_table
from ..data.direction_rings import SNAP, direction_rings
from ..data.ubo2014 import YUV_TO_RGB
from .bsdf import btf_directions, diffuse_sample, resolve_file
from .uv_transform import UVTransform

PLUGIN_NAME = "btftable"


def _snap(f):
    """A fraction within :data:`SNAP` of 0 or 1 is 0 or 1 (direction_rings.py)."""
    return dr.select(f < SNAP, 0.0, dr.select(f > 1.0 - SNAP, 1.0, f))


class _RingLookup:
    """The Dr.Jit version of :func:`neubtf_mi.data.direction_rings.ring_weights`."""

    def __init__(self, dirs: np.ndarray, what: str):
        rings = direction_rings(dirs, what)
        self.thetas = [float(t) for t in rings.theta]          # literals: ring search
        self.theta = mi.Float(rings.theta.astype(np.float32))
        self.count = mi.UInt32(rings.count.astype(np.uint32))
        self.count_f = mi.Float(rings.count.astype(np.float32))
        self.phi0 = mi.Float(rings.phi0.astype(np.float32))
        self.start = mi.UInt32(rings.start.astype(np.uint32))
        self.order = mi.UInt32(rings.order.astype(np.uint32))

    def weights(self, d, active):
        """``[(index, weight)] * 4`` of unit vectors ``d`` (lanes ``active``)."""
        theta = dr.atan2(dr.sqrt(dr.fma(d.x, d.x, d.y * d.y)), d.z)   # accurate near rings
        phi = dr.atan2(d.y, d.x)
        above = mi.Int32(-1)
        for t in self.thetas:
            above += dr.select(theta >= t, 1, 0)
        last = len(self.thetas) - 1
        lo = mi.UInt32(dr.clip(above, 0, last))
        hi = mi.UInt32(dr.clip(above + 1, 0, last))
        inside = (above >= 0) & (above < last)
        t_lo = dr.gather(mi.Float, self.theta, lo, active)
        t_hi = dr.gather(mi.Float, self.theta, hi, active)
        t = _snap(dr.select(inside, (theta - t_lo) / dr.select(inside, t_hi - t_lo, 1.0), 0.0))
        out = []
        for ring, wr in ((lo, 1.0 - t), (hi, t)):
            n = dr.gather(mi.UInt32, self.count, ring, active)
            n_f = dr.gather(mi.Float, self.count_f, ring, active)
            s = (phi - dr.gather(mi.Float, self.phi0, ring, active)) * n_f * (0.5 / math.pi)
            s = s - n_f * dr.floor(s / n_f)                      # [0, n)
            i0f = dr.floor(s)
            f = _snap(s - i0f)
            i0 = mi.Int32(i0f)
            # s rounds up to n just below an azimuth of phi0: that is slot 0
            i0 = mi.UInt32(dr.clip(dr.select(i0 >= mi.Int32(n), i0 - mi.Int32(n), i0),
                                   0, mi.Int32(n) - 1))
            i1 = dr.select(i0 + 1 >= n, 0, i0 + 1)
            base = dr.gather(mi.UInt32, self.start, ring, active)
            for i, w in ((i0, wr * (1.0 - f)), (i1, wr * f)):
                out.append((dr.gather(mi.UInt32, self.order, base + i, active), w))
        return out


class BTFTable(mi.BSDF):
    """Mitsuba BSDF backed by a tabulated BTF file (see module doc)."""

    def __init__(self, props: mi.Properties):
        # Everything that can fail runs before the base class registers this instance
        # with Dr.Jit: a half-built instance left registered would be reached by a
        # later evaluated-mode dispatch (render/integrator.py, eval_pdf_sample).
        state = self._load(props)
        super().__init__(props)
        self.__dict__.update(state)
        flags = (mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
                 | mi.BSDFFlags.SpatiallyVarying)
        self.m_components = [flags]
        self.m_flags = flags

    @staticmethod
    def _load(props) -> dict:
        """The instance's attributes from ``props`` (the table file read and checked)."""
        if "filename" not in props:
            raise ValueError("btftable: the 'filename' parameter (path of a table file written "
                             "by neubtf factorise) is required: "
                             "<string name=\"filename\" value=\"table.npz\"/>")
        path = resolve_file(str(props.get("filename")), PLUGIN_NAME, "table file")
        table = btf_table.load(path)
        out = {"path": path, "kind": table.kind, "k": table.k,
               "height": table.resolution[0], "width": table.resolution[1],
               "n_lights": len(table.lights), "n_views": len(table.views),
               "lights": _RingLookup(table.lights, f"{path}: lights"),
               "views": _RingLookup(table.views, f"{path}: views"),
               "memory_bytes": table.memory_bytes(),
               "to_uv": UVTransform.from_properties(props)}
        if table.kind == "full":
            out["full"] = mi.Float(np.ascontiguousarray(table.rho, np.float32).ravel())
        else:
            out["angular"] = mi.Float(np.ascontiguousarray(table.angular, np.float32).ravel())
            out["spatial"] = mi.Float(np.ascontiguousarray(table.spatial, np.float32).ravel())
        return out

    # -- the lookup -----------------------------------------------------------
    def _texels(self, uv, active):
        """``[(flat texel index, weight)] * 4``: bilinear, periodic."""
        uv = self._uv_of(uv)
        w, h = self.width, self.height
        x = uv.x * w - 0.5
        y = uv.y * h - 0.5
        x0, y0 = dr.floor(x), dr.floor(y)
        fx, fy = x - x0, y - y0
        x0 = x0 - w * dr.floor(x0 / w)
        y0 = y0 - h * dr.floor(y0 / h)
        ix0 = mi.UInt32(dr.clip(mi.Int32(x0), 0, w - 1))
        iy0 = mi.UInt32(dr.clip(mi.Int32(y0), 0, h - 1))
        ix1 = dr.select(ix0 + 1 >= w, 0, ix0 + 1)
        iy1 = dr.select(iy0 + 1 >= h, 0, iy0 + 1)
        return [(iy0 * w + ix0, (1 - fx) * (1 - fy)), (iy0 * w + ix1, fx * (1 - fy)),
                (iy1 * w + ix0, (1 - fx) * fy), (iy1 * w + ix1, fx * fy)]

    def _uv_of(self, uv):
        uv = uv if self.to_uv is None else self.to_uv.point(uv)
        finite = dr.isfinite(uv.x) & dr.isfinite(uv.y) & (dr.abs(uv.x) < 1e7) \
            & (dr.abs(uv.y) < 1e7)
        return dr.select(finite, uv, mi.Point2f(0.0))

    def reflectance(self, uv, light, view, active=True):
        """``rho(uv, light, view)`` (linear RGB), 0 below either horizon or for
        non-finite input; plain Dr.Jit, the lookup of the module doc."""
        active = (mi.Bool(active) & (light.z > 0) & (view.z > 0)
                  & dr.isfinite(light.x + light.y) & dr.isfinite(view.x + view.y))
        up = mi.Vector3f(0, 0, 1)
        light = dr.select(active, light, up)
        view = dr.select(active, view, up)
        lights = self.lights.weights(light, active)
        views = self.views.weights(view, active)
        pairs = [(il * self.n_views + iv, wl * wv) for il, wl in lights for iv, wv in views]
        texels = self._texels(uv, active)
        n_xy = self.width * self.height
        if self.kind == "full":
            value = dr.zeros(mi.Color3f)
            for lv, wp in pairs:
                row = lv * n_xy
                for xy, wt in texels:
                    value += (wp * wt) * dr.gather(mi.Color3f, self.full, row + xy, active)
            rgb = value
        else:
            k = self.k
            yuv = dr.zeros(mi.Color3f)
            for c in range(k):
                a = dr.zeros(mi.Color3f)
                for lv, wp in pairs:
                    a += wp * dr.gather(mi.Color3f, self.angular, lv * k + c, active)
                s = dr.zeros(mi.Color3f)
                for xy, wt in texels:
                    s += wt * dr.gather(mi.Color3f, self.spatial, xy * k + c, active)
                yuv += a * s
            m = YUV_TO_RGB.tolist()          # Python floats: a numpy scalar would read the lanes
            rgb = mi.Color3f(*(m[r][0] * yuv.x + m[r][1] * yuv.y + m[r][2] * yuv.z
                               for r in range(3)))
        return dr.select(active, dr.maximum(rgb, 0.0), 0.0)

    def _enabled(self, ctx, active):
        return mi.Bool(active) & ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 0)

    def _rho(self, ctx, si, wo, active):
        light, view = btf_directions(si, wo, ctx.mode)
        return self.reflectance(si.uv, light, view, self._enabled(ctx, active))

    def _pdf(self, ctx, si, wo, active):
        ok = (self._enabled(ctx, active) & (mi.Frame3f.cos_theta(si.wi) > 0)
              & dr.isfinite(si.wi.x + si.wi.y))
        pdf = mi.warp.square_to_cosine_hemisphere_pdf(wo)
        return dr.select(ok & (pdf > 0) & dr.isfinite(pdf), pdf, 0.0)

    # -- BSDF interface ------------------------------------------------------
    def eval(self, ctx, si, wo, active=True):
        # rho(light, view) cos(theta_wo) in both modes (render/bsdf.py)
        return self._rho(ctx, si, wo, active) * mi.Frame3f.cos_theta(wo)

    def pdf(self, ctx, si, wo, active=True):
        return self._pdf(ctx, si, wo, active)

    def eval_pdf(self, ctx, si, wo, active=True):
        return self.eval(ctx, si, wo, active), self._pdf(ctx, si, wo, active)

    def sample(self, ctx, si, sample1, sample2, active=True):
        wo = mi.warp.square_to_cosine_hemisphere(sample2)
        pdf = self._pdf(ctx, si, wo, active)
        bs = diffuse_sample(wo, pdf)
        rho = self._rho(ctx, si, wo, mi.Bool(active) & (pdf > 0))
        # eval / pdf = rho cos / (cos / pi) = pi rho, without dividing by a cosine
        return bs, dr.select(pdf > 0, rho * math.pi, 0.0)

    def eval_pdf_sample(self, ctx, si, wo, sample1, sample2, active=True):
        value, pdf = self.eval_pdf(ctx, si, wo, active)
        bs, weight = self.sample(ctx, si, sample1, sample2, active)
        return value, pdf, bs, weight

    def traverse(self, callback):
        pass

    def parameters_changed(self, keys=[]):
        pass

    def to_string(self):
        size = (f"{self.k} components per channel" if self.kind == "factorised" else "full")
        return (f"BTFTable[\n  filename = {self.path},\n  {self.n_lights} lights x "
                f"{self.n_views} views, {self.height} x {self.width} texels, {size},\n"
                f"  memory = {self.memory_bytes} bytes, to_uv = {self.to_uv}\n]")


def register_plugin() -> None:
    """Register ``btftable`` for the active variant (idempotent per variant)."""
    from .registry import register_once
    register_once(mi.register_bsdf, PLUGIN_NAME, lambda props: BTFTable(props))
