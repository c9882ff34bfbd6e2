"""Fitting a neural BTF: batches (:mod:`.batches`), the loss, the optimisation step
(:mod:`.fit`), the one training loop with checkpoints (:mod:`.trainer`), held-out
evaluation (:mod:`.heldout`) and the importance sampler's objective (:mod:`.sampler_fit`)."""
