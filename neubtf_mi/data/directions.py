"""Direction designs of the generator: which (wi, wo) pairs a dataset is rendered for.

numpy only. Per image (:func:`direction_pairs`): ``n`` pairs, each shared by all the
texels of its images. Per texel (:func:`texel_direction_pairs`): ``n`` pairs for every
texel, a design of its own. Both map the unit square onto the cap theta <= 80 degrees
uniformly in solid angle (:func:`_cap_map`).
"""

from __future__ import annotations

import math

import numpy as np

DISTRIBUTIONS = ("stratified", "specular", "ubo2003")

#: Bonn BTF sampling (UBO2003; the UBO2014 set is denser): theta in 15 degree steps,
#: with this many azimuths per ring: 1 + 6 + 12 + 18 + 20 + 24 = 81 directions.
UBO_RINGS = ((0, 1), (15, 6), (30, 12), (45, 18), (60, 20), (75, 24))

#: Largest polar angle of the stratified random directions (degrees).
MAX_THETA_DEG = 80.0
#: ``specular`` distribution: the share of pairs drawn near the mirror
#: configuration, and how far their half vector may be from the normal.
SPECULAR_SHARE = 0.5
SPECULAR_CAP_DEG = 30.0


#: ``directions="auto"`` (the generator's default): pairs per image by base BSDF.
#: Glossy plastics (GGX alpha <= GLOSSY_ALPHA) need more: with 256 stratified pairs
#: only ~18 have their half vector within 15 degrees of the normal, and a roughplastic
#: alpha 0.2 material loses its highlight; 1,024 pairs keep it. Not conductors, which
#: lose at the default view with them and take per-texel data instead
#: (experiments/glossy-directions).
DEFAULT_PAIRS, GLOSSY_PAIRS, GLOSSY_ALPHA = 256, 1024, 0.3


#: ``per_texel="auto"`` (the generator's default): bases whose data is per texel,
#: every glossy one: per-texel data fits the glossy bases' renders better on the
#: fidelity suite under the MSE loss, and the diffuse ones as well per image
#: (experiments/default-recipe).
PER_TEXEL_BASES = ("roughplastic", "roughconductor")


def default_per_texel(bsdf: str) -> bool:
    """``per_texel="auto"``: True for the bases in :data:`PER_TEXEL_BASES`."""
    return bsdf in PER_TEXEL_BASES


def default_pairs(bsdf: str, roughness: float) -> int:
    """Pairs per image for ``directions="auto"``: :data:`GLOSSY_PAIRS` for a rough
    plastic base of GGX alpha <= :data:`GLOSSY_ALPHA`, else 256."""
    glossy = bsdf == "roughplastic" and roughness <= GLOSSY_ALPHA
    return GLOSSY_PAIRS if glossy else DEFAULT_PAIRS


def check_distribution(distribution: str) -> None:
    """A ValueError unless ``distribution`` is one of :data:`DISTRIBUTIONS`."""
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {DISTRIBUTIONS}, got {distribution!r}")


def spherical(theta, phi) -> np.ndarray:
    """(theta from the zenith, phi) in radians -> unit vectors, z up, float32 [..., 3]:
    (sin t cos p, sin t sin p, cos t). The one definition (UBO2014's angles use it too)."""
    theta, phi = np.asarray(theta, np.float64), np.asarray(phi, np.float64)
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], -1).astype(np.float32)


def ubo_directions() -> np.ndarray:
    """The 81 directions of the Bonn BTF sampling, [81, 3]."""
    out = []
    for theta, n_phi in UBO_RINGS:
        phi = np.arange(n_phi) * (2 * np.pi / n_phi)
        out.append(spherical(np.full(n_phi, np.radians(theta)), phi))
    return np.concatenate(out)


def direction_pairs(n: int | None, distribution: str = "stratified", seed: int = 0,
                    max_theta_deg: float = MAX_THETA_DEG) -> tuple[np.ndarray, np.ndarray]:
    """``n`` (wi, wo) pairs, each [n, 3] float32 unit vectors with z > 0.

    ``stratified``: a Latin hypercube over (wi, wo) in 4D, mapped uniformly in solid
    angle onto the cap theta <= ``max_theta_deg``. ``specular``: the same for half
    of the pairs, and the other half near the mirror configuration
    (:func:`_near_mirror_pairs`), for glossy materials. ``ubo2003``: pairs of the fixed Bonn set
    (81 x 81 = 6561 pairs); ``n`` of them drawn without replacement (all if n is None).
    """
    rng = np.random.default_rng(seed)
    check_distribution(distribution)
    if distribution == "ubo2003":
        dirs = ubo_directions()
        total = len(dirs) ** 2
        n = total if n is None else n
        if not 1 <= n <= total:
            raise ValueError(f"directions: the 'ubo2003' set has {total} pairs, asked for {n}")
        pick = np.sort(rng.choice(total, size=n, replace=False))
        return dirs[pick // len(dirs)], dirs[pick % len(dirs)]
    if n is None or n < 1:
        raise ValueError(f"directions must be >= 1, got {n}")
    zmin, to_dir = _cap_map(max_theta_deg)

    def latin(m, dims):
        return (np.stack([rng.permutation(m) for _ in range(dims)], 1) + rng.random((m, dims))) / m

    n_spec = int(round(SPECULAR_SHARE * n)) if distribution == "specular" else 0
    lhs = latin(n - n_spec, 4)
    wi, wo = to_dir(lhs[:, 0], lhs[:, 1]), to_dir(lhs[:, 2], lhs[:, 3])
    if n_spec:
        s_wi, s_wo = _near_mirror_pairs(n_spec, zmin, latin, to_dir)
        wi, wo = np.concatenate([wi, s_wi]), np.concatenate([wo, s_wo])
    return wi, wo


def _cap_map(max_theta_deg: float):
    """(u, v) in [0, 1)^2 -> a direction uniform in solid angle on the cap
    theta <= ``max_theta_deg`` (z = 1 - u (1 - z_min), phi = 2 pi v)."""
    zmin = math.cos(math.radians(max_theta_deg))
    return zmin, lambda a, b: spherical(np.arccos(1 - a * (1 - zmin)), 2 * np.pi * b)


def texel_direction_pairs(n: int, texels: int, distribution: str = "stratified",
                          seed=0, max_theta_deg: float = MAX_THETA_DEG
                          ) -> tuple[np.ndarray, np.ndarray]:
    """``n`` (wi, wo) pairs for each of ``texels`` texels: two [n, texels, 3] arrays.

    ``stratified``: for every texel its ``n`` pairs are a Latin hypercube of their
    own in the 4D (wi, wo) square (each coordinate stratified in ``n`` strata), mapped
    onto the cap as in :func:`direction_pairs`; neighbouring texels' designs are
    independent, so an image (one index of ``n``) mixes directions freely.
    ``specular``: the same for ``1 - SPECULAR_SHARE`` of each texel's pairs, the rest
    near the mirror configuration (:func:`_near_mirror_pairs`), shuffled into place.
    ``ubo2003``: uniform picks of the 81 x 81 Bonn (UBO2003) pairs.
    """
    if n < 1 or texels < 1:
        raise ValueError(f"texel_direction_pairs: n and texels must be >= 1, got {n}, {texels}")
    check_distribution(distribution)
    rng = np.random.default_rng(seed)
    if distribution == "ubo2003":
        dirs = ubo_directions()
        pick = rng.integers(len(dirs) ** 2, size=(n, texels))
        return dirs[pick // len(dirs)], dirs[pick % len(dirs)]
    zmin, to_dir = _cap_map(max_theta_deg)
    n_spec = int(round(SPECULAR_SHARE * n)) if distribution == "specular" else 0
    m = n - n_spec
    ranks = np.broadcast_to(np.arange(m), (texels, m))
    # [texels, m] per coordinate: a random permutation of the m strata per texel.
    a = [((rng.permuted(ranks, axis=1) + rng.random((texels, m))) / m) for _ in range(4)]
    wi, wo = to_dir(a[0], a[1]), to_dir(a[2], a[3])           # [texels, m, 3]
    if n_spec:
        def latin(k, dims):
            return (np.stack([rng.permutation(k) for _ in range(dims)], 1)
                    + rng.random((k, dims))) / k
        s_wi, s_wo = _near_mirror_pairs(n_spec * texels, zmin, latin, to_dir)
        wi = np.concatenate([wi, s_wi.reshape(texels, n_spec, 3)], 1)
        wo = np.concatenate([wo, s_wo.reshape(texels, n_spec, 3)], 1)
        order = rng.permuted(np.broadcast_to(np.arange(n), (texels, n)), axis=1)
        wi = np.take_along_axis(wi, order[..., None], 1)
        wo = np.take_along_axis(wo, order[..., None], 1)
    return (np.ascontiguousarray(wi.transpose(1, 0, 2), np.float32),
            np.ascontiguousarray(wo.transpose(1, 0, 2), np.float32))


def _near_mirror_pairs(n: int, zmin: float, latin, to_dir) -> tuple[np.ndarray, np.ndarray]:
    """``n`` pairs whose half vector is within :data:`SPECULAR_CAP_DEG` of the normal.

    Why: a glossy lobe is narrow in the half vector ``h = (wi + wo) / |wi + wo|``;
    stratified pairs put only ~7 % of ``h`` within 15 degrees of the normal, so
    a network sees few highlights. Here ``wi`` is stratified on the cap, the
    half vector's angle is uniform in ``[0, cap]`` (so half of them are within
    cap/2) and its azimuth uniform, and ``wo = 2 (wi . h) h - wi`` is the
    mirror of ``wi`` about ``h``; pairs whose ``wo`` falls outside the cap are
    drawn again. ``latin`` and ``to_dir`` are :func:`direction_pairs`' Latin
    hypercube and its map onto the cap.
    """
    cap = math.radians(SPECULAR_CAP_DEG)
    wi_out, wo_out = [], []
    need = n
    while need > 0:
        m = max(need * 2, 16)
        a = latin(m, 4)
        wi = to_dir(a[:, 0], a[:, 1])
        h = spherical(a[:, 2] * cap, 2 * np.pi * a[:, 3])
        wo = 2 * np.sum(wi * h, axis=1, keepdims=True) * h - wi
        wo /= np.linalg.norm(wo, axis=1, keepdims=True)
        ok = wo[:, 2] >= zmin
        wi_out.append(wi[ok][:need]), wo_out.append(wo[ok][:need].astype(np.float32))
        need -= int(min(ok.sum(), need))
    return np.concatenate(wi_out), np.concatenate(wo_out)
