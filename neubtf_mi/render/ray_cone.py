"""Ray cones: the footprint a path carries, and its uv-space projection at a hit.

After Akenine-Möller et al., "Improved Shader and Texture Level of Detail Using
Ray Cones", JCGT 10(1), 2021 (and Ray Tracing Gems, ch. 20). A cone is a
``width`` (diameter at the current vertex, world units) and a ``spread`` (full
opening angle, radians); after a segment of length ``t`` the width is
``width + spread * t`` (small-angle form of ``2 t tan(spread / 2)``).

Conventions follow mitsuba3 PR #1964 (``RayCone``, ``cone_scale``,
``si.footprint``), which Mitsuba 3.9.1 does not have: the cone starts at the
pixel's size, scaled by ``cone_scale``, and the uv footprint is a pair of
*conjugate diameters* of the projected ellipse. Mitsuba 3.9.1 has no
``si.footprint``, so the pair travels in ``si.duv_dx`` and ``si.duv_dy``.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi

#: Floor of |cos(theta)| between the ray and the surface in the projection.
#: At exactly grazing incidence the major axis ``width / cos`` is infinite; the
#: floor caps it at 10^4 widths, far beyond any trained level (lod is clamped to
#: the trained range afterwards anyway), and keeps every value finite.
COS_MIN = 1e-4
#: Relative floor of det(J^T J) = |dp/du|^2 |dp/dv|^2 sin^2(angle): below it the
#: uv parameterisation is degenerate (dp/du = 0 at a sphere's pole, collapsed
#: triangles) and the footprint is reported as zero (= no level-of-detail
#: information; the BSDF then uses its ``lod`` as for a stock integrator).
DET_MIN = 1e-10
#: Largest spread a single non-delta bounce adds (a cone over the hemisphere).
MAX_BOUNCE_SPREAD = math.pi


def sensor_cone(ray, cone_scale: float):
    """``(width, spread)`` of primary rays from the sensor's ray differentials.

    ``d_x``/``d_y`` are the directions one pixel over, so the angle between
    ``d`` and them is the pixel's angular size (``atan(2 tan(fov/2) / H)`` at
    the centre of a perspective camera); ``o_x``/``o_y`` give an orthographic
    camera its pixel width. Geometric mean of the two axes (square pixels:
    either one). A ray without differentials gets a zero cone.
    """
    if not isinstance(ray, mi.RayDifferential3f):
        return mi.Float(0.0), mi.Float(0.0)
    # |d_x - d| is the chord of the pixel's angle; equal to it to O(angle^3).
    spread = dr.sqrt(dr.norm(ray.d_x - ray.d) * dr.norm(ray.d_y - ray.d))
    width = dr.sqrt(dr.norm(ray.o_x - ray.o) * dr.norm(ray.o_y - ray.o))
    has = mi.Bool(ray.has_differentials)
    return (dr.select(has, width * cone_scale, 0.0),
            dr.select(has, spread * cone_scale, 0.0))


def bounce_spread(spread, pdf, delta):
    """The cone's spread after a bounce that sampled a direction of density ``pdf``.

    * delta (specular) bounce: unchanged (surface curvature is ignored, as for
      a flat mirror);
    * any other bounce (``diffuse``, ``neubtf``, glossy): one sample stands for
      the solid angle ``1 / pdf`` around its direction; a cone of that solid
      angle has full angle ``gamma`` with ``pi (gamma/2)^2 = 1 / pdf``, so the
      spread grows by ``gamma = 2 / sqrt(pi pdf)``, at most ``MAX_BOUNCE_SPREAD``.
      For ``neubtf``'s cosine sampling at normal exit (pdf = 1/pi) that is 2 rad:
      indirect light sees a strongly prefiltered (coarse) level, as it should.
    """
    grow = dr.minimum(2.0 * dr.rsqrt(dr.maximum(math.pi * pdf, 1e-30)), MAX_BOUNCE_SPREAD)
    return dr.select(delta, spread, spread + dr.select(pdf > 0, grow, MAX_BOUNCE_SPREAD))


def world_to_uv(si, v):
    """uv change of a tangent vector ``v``: least squares of ``[dp/du dp/dv] duv = v``.

    Normal equations of the 3x2 system (as Mitsuba's ``compute_uv_partials``):
    ``duv = (J^T J)^-1 J^T v``; zero where the parameterisation is degenerate.
    """
    a00 = dr.dot(si.dp_du, si.dp_du)
    a01 = dr.dot(si.dp_du, si.dp_dv)
    a11 = dr.dot(si.dp_dv, si.dp_dv)
    det = dr.fma(a00, a11, -a01 * a01)
    ok = (det > DET_MIN * a00 * a11) & (a00 * a11 > 0) & dr.isfinite(det)
    inv_det = dr.select(ok, dr.rcp(dr.select(ok, det, 1.0)), 0.0)
    b0 = dr.dot(si.dp_du, v)
    b1 = dr.dot(si.dp_dv, v)
    return mi.Vector2f(dr.fma(a11, b0, -a01 * b1) * inv_det,
                       dr.fma(a00, b1, -a01 * b0) * inv_det)


def project_cone(si, d, width):
    """Conjugate uv diameters ``(duv_major, duv_minor)`` of a cone hitting ``si``.

    A cone of diameter ``width`` along the unit direction ``d`` meets the
    tangent plane (geometric normal ``n``) in an ellipse (first order: the
    cone as a cylinder over the footprint): its minor diameter is ``width``,
    perpendicular to ``d`` within the plane; its major diameter is
    ``width / |cos theta|``, along the projection of ``d`` onto the plane.
    At normal incidence the projection of ``d`` vanishes and the ellipse is a
    circle: any orthogonal pair of the tangent frame serves.
    """
    frame = mi.Frame3f(si.n)
    dl = frame.to_local(d)
    cos = dr.abs(dl.z)
    r2 = dr.fma(dl.x, dl.x, dl.y * dl.y)
    ok = r2 > 1e-12
    inv_r = dr.rsqrt(dr.select(ok, r2, 1.0))
    ax = dr.select(ok, dl.x * inv_r, 1.0)
    ay = dr.select(ok, dl.y * inv_r, 0.0)
    major = width / dr.maximum(cos, COS_MIN)
    e_major = (frame.s * ax + frame.t * ay) * major
    e_minor = (frame.t * ax - frame.s * ay) * width
    w_ok = dr.isfinite(width) & (width > 0)
    zero = mi.Vector2f(0.0)
    return (dr.select(w_ok, world_to_uv(si, e_major), zero),
            dr.select(w_ok, world_to_uv(si, e_minor), zero))
