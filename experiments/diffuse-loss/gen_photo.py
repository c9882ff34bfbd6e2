"""The fidelity suite's ``photo-diffuse`` maps (the photograph, height scale 0.06, diffuse
base) generated at ``neubtf generate``'s defaults (64², 256 pairs per image, every
level, 8 spp, seed 0): ``python3 experiments/diffuse-loss/gen_photo.py OUT``."""
import sys

import drjit as dr

import neubtf_mi
from neubtf_mi.data.generate import generate
from neubtf_mi.jobs.fidelity import PHOTO_HEIGHT_SCALE, photo_maps

neubtf_mi.set_variant()
dr.set_thread_count(1)
height, albedo = photo_maps(64)
generate(height, albedo, sys.argv[1], height_scale=PHOTO_HEIGHT_SCALE, bsdf="diffuse",
         resolution=64, meta={"material": "photo-diffuse"})
