"""Seeds of renders that must be independent of each other.

Pass ``i`` of a render at ``seed`` is seeded ``seed + i * SEED_STRIDE``, and so
are the images of a batch (the generator's, the validation's) that should not
share samples. A prime, so that strided seeds of nearby base seeds do not
coincide soon.
"""

SEED_STRIDE = 7919
