"""BTF data: the dataset format (numpy only), procedural presets, the generator.

Only the format is imported here, so ``import neubtf_mi.data`` stays light; the
Mitsuba generator lives in :mod:`neubtf_mi.data.generate`.
"""

from .dataset import (  # noqa: F401
    FORMAT_NAME,
    FORMAT_VERSION,
    BTFDataset,
    DatasetError,
    DatasetWriter,
    load_dataset,
    read_meta,
    split_by_pair,
    write_dataset,
)

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "BTFDataset", "DatasetError", "DatasetWriter",
           "load_dataset", "read_meta", "split_by_pair", "write_dataset"]
