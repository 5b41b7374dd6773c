"""Episode datasets: the public LeWM HDF5 layout, the manifest, and the generators."""

from intact.data.hdf5 import EpisodeDataset, MissingColumnError, write_dataset
from intact.data.manifest import (
    Manifest,
    content_sha256,
    draw_pairs,
    load_manifest,
    sha256_file,
    split_episodes,
)

__all__ = [
    "EpisodeDataset",
    "Manifest",
    "MissingColumnError",
    "content_sha256",
    "draw_pairs",
    "load_manifest",
    "sha256_file",
    "split_episodes",
    "write_dataset",
]
