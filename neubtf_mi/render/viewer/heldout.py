"""A dataset's held-out images for the viewer (``neubtf view --data``).

The page shows, beside the network, the held-out image whose ``(light, view)``
pair is nearest to the current one (the view from the patch's centre), and the
network evaluated at that image's texel centres with its pair and level: data
and network side by side for the same queries. Held-out means the dataset's
test split (``meta.json``'s split, the images no training step reads), as
``neubtf eval`` scores them; of a per-texel dataset these are its fixed-pair
images.
"""

from __future__ import annotations

import base64

import numpy as np

from ...data.dataset import load_dataset

#: The most bytes of float16 images a page embeds (beyond it, refused with a message).
MAX_BYTES = 64 << 20


def heldout_record(path) -> dict:
    """The page's record of the held-out images of the dataset at ``path``."""
    ds = load_dataset(path)
    h, w = ds.resolution
    images = np.sort(np.asarray(ds.test_indices, np.int64))
    if len(images) == 0:
        raise ValueError(f"--data {path}: the dataset holds out no image (its test split "
                         "is empty)")
    need = len(images) * h * w * 3 * 2
    if need > MAX_BYTES:
        raise ValueError(f"--data {path}: its {len(images)} held-out images of {w}×{h} "
                         f"would add {need / 2**20:.0f} MiB to the page (at most "
                         f"{MAX_BYTES >> 20} MiB)")
    out = []
    for n in images:
        wi, wo = ds.image_pair(int(n))
        rgb = np.asarray(ds.rgb[n], np.float32).astype("<f2")
        out.append({"index": int(n), "wi": [float(x) for x in wi], "wo": [float(x) for x in wo],
                    "lod": float(ds.lod[n]),
                    "data": base64.b64encode(rgb.tobytes()).decode("ascii")})
    return {"name": ds.path.name, "width": int(w), "height": int(h), "images": out}
