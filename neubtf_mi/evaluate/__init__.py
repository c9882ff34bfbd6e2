"""How good and how fast a material is where it is used: in a render against its
path-traced micro-geometry (:mod:`.validate`, :mod:`.validate_image`), the
transport-mode test scene (:mod:`.transport`) and the render benchmark
(:mod:`.render_bench`). Scale-free metrics are :mod:`neubtf_mi.metrics`."""
