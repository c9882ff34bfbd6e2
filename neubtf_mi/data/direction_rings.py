"""Direction sets made of rings, and the interpolation between their directions.

numpy only. The direction sets of Bonn's BTFs are rings: UBO2003 (the generator's
``--distribution ubo2003``, :func:`~neubtf_mi.data.directions.ubo_directions`) has 6
rings of 15 degree steps, UBO2014's Dome 1 10 rings (``ubo2014.ubo_dome1_angles``);
every ring holds directions of one polar angle ``theta`` at evenly spaced azimuths
``phi0 + 2 pi i / n``. A tabulated BTF on such a set is looked up between its
directions by **bilinear interpolation in (theta, phi) between rings**
(:func:`ring_weights`), separately for the light and the view:

* the two rings around the direction's ``theta`` (``t`` its fraction of the way from
  the lower ring to the upper), the lower ring alone above the last ring's ``theta``,
  the first alone below the first ring's;
* on each of the two rings, the two directions around the azimuth (``f`` its fraction
  of the way between them, periodic); a ring of one direction (the pole) is that one;
* the four weights ``(1 - t)(1 - f_lo)``, ``(1 - t) f_lo``, ``t (1 - f_hi)``,
  ``t f_hi``: non-negative, summing to 1, and at a tabulated direction the whole
  weight on that direction.

Fractions ``t`` and ``f`` within :data:`SNAP` of 0 or 1 are taken as 0 or 1: in float32
the azimuth's fraction is only good to a few 1e-6 on a ring of 24, and a tabulated
direction then gets its own value, not one mixed with a neighbour's.

A (light, view) pair then has ``4 x 4`` tabulated pairs with the products of the two
directions' weights. This module is the reference of the ``btftable`` BSDF's Dr.Jit
version (:mod:`neubtf_mi.render.btftable`; tests compare the two).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Directions of one ring differ in polar angle by less than this (radians).
THETA_TOLERANCE = 2e-3
#: Interpolation fractions this close to 0 or 1 are 0 or 1.
SNAP = 1e-5
#: A ring's azimuths are ``phi0 + 2 pi i / n`` within this (radians).
PHI_TOLERANCE = 2e-3


class RingError(ValueError):
    """A direction set that is not made of rings of evenly spaced azimuths."""


@dataclass(frozen=True)
class Rings:
    """A direction set as rings: ring ``r`` has ``count[r]`` directions of polar angle
    ``theta[r]`` (ascending) at azimuths ``phi0[r] + 2 pi i / count[r]``; the one at
    ring slot ``start[r] + i`` is direction ``order[start[r] + i]`` of the set."""
    theta: np.ndarray      # [R] float64, radians, ascending
    count: np.ndarray      # [R] int64
    phi0: np.ndarray       # [R] float64, radians
    start: np.ndarray      # [R] int64
    order: np.ndarray      # [N] int64: ring slot -> index into the direction set

    def __len__(self) -> int:
        return int(len(self.order))


def polar_angles(dirs) -> tuple[np.ndarray, np.ndarray]:
    """(theta, phi) in radians of unit vectors [..., 3], z up."""
    d = np.asarray(dirs, np.float64)
    theta = np.arccos(np.clip(d[..., 2] / np.maximum(np.linalg.norm(d, axis=-1), 1e-30), -1, 1))
    return theta, np.arctan2(d[..., 1], d[..., 0])


def direction_rings(dirs, what: str = "directions") -> Rings:
    """The rings of the direction set ``dirs`` [N, 3]; :class:`RingError` naming ``what``
    when it is not made of rings of evenly spaced azimuths (or holds a direction twice)."""
    d = np.asarray(dirs, np.float64).reshape(-1, 3)
    if len(d) == 0 or not np.all(np.isfinite(d)):
        raise RingError(f"{what}: {len(d)} directions, not all finite")
    theta, phi = polar_angles(d)
    by_theta = np.argsort(theta, kind="stable")
    groups, current = [], [by_theta[0]]
    for i in by_theta[1:]:
        if theta[i] - theta[current[0]] < THETA_TOLERANCE:
            current.append(i)
        else:
            groups.append(current)
            current = [i]
    groups.append(current)
    thetas, counts, phi0s, starts, order = [], [], [], [], []
    for g in groups:
        g = np.asarray(g)
        t = float(np.mean(theta[g]))
        n = len(g)
        if t < THETA_TOLERANCE:
            if n != 1:
                raise RingError(f"{what}: {n} directions at the pole (a ring of the pole "
                                "holds one)")
            p = np.zeros(1)
        else:
            p = np.mod(phi[g], 2 * np.pi)
        sort = np.argsort(p, kind="stable")
        g, p = g[sort], p[sort]
        step = 2 * np.pi / n
        # phi0: the azimuth of the first direction, refined by the mean offset
        offsets = np.angle(np.exp(1j * (p - p[0] - step * np.arange(n))))
        if np.max(np.abs(offsets)) > PHI_TOLERANCE:
            raise RingError(
                f"{what}: the {n} directions at theta {math.degrees(t):.2f} degrees are not "
                f"evenly spaced in azimuth (off by up to "
                f"{math.degrees(np.max(np.abs(offsets))):.2f} degrees); interpolation "
                "between directions needs rings of evenly spaced azimuths")
        thetas.append(t)
        counts.append(n)
        phi0s.append(float(p[0] + offsets.mean()))
        starts.append(len(order))
        order.extend(g.tolist())
    return Rings(np.array(thetas), np.array(counts, np.int64), np.array(phi0s),
                 np.array(starts, np.int64), np.array(order, np.int64))


def _snap(f):
    return np.where(f < SNAP, 0.0, np.where(f > 1 - SNAP, 1.0, f))


def ring_weights(rings: Rings, dirs) -> tuple[np.ndarray, np.ndarray]:
    """The interpolation of the module doc at unit vectors ``dirs`` [..., 3]:
    ``(index [..., 4] into the direction set, weight [..., 4])``."""
    theta, phi = polar_angles(dirs)
    r_count = len(rings.theta)
    above = np.sum(theta[..., None] >= rings.theta, axis=-1) - 1      # -1 .. R-1
    lo = np.clip(above, 0, r_count - 1)
    hi = np.clip(above + 1, 0, r_count - 1)
    inside = (above >= 0) & (above < r_count - 1)
    span = np.where(inside, rings.theta[hi] - rings.theta[lo], 1.0)
    t = _snap(np.where(inside, (theta - rings.theta[lo]) / span, 0.0))
    index, weight = [], []
    for ring, wr in ((lo, 1 - t), (hi, t)):
        n = rings.count[ring]
        s = np.mod((phi - rings.phi0[ring]) * n / (2 * np.pi), n)
        i0 = np.floor(s)
        f = _snap(s - i0)
        i0 = np.mod(i0.astype(np.int64), n)
        i1 = np.mod(i0 + 1, n)
        base = rings.start[ring]
        index += [rings.order[base + i0], rings.order[base + i1]]
        weight += [wr * (1 - f), wr * f]
    return np.stack(index, -1), np.stack(weight, -1)
