"""Demonstration collection, the episode store, training datasets and export.

>>> from tacbench.data import CollectConfig, collect, EpisodeStore
>>> summary = collect(CollectConfig(task="stack_cube", episodes=4, workers=2, out="demos"))
>>> store = EpisodeStore.open("demos")

The torch training dataset (``WindowDataset``) needs the ``torch`` extra; it is imported on
first use.
"""

from tacbench._protocol import derive_seed
from tacbench.data.collect import CollectConfig, run_expert_episode
from tacbench.data.collect import run as collect
from tacbench.data.features import Feature, FeatureSpec
from tacbench.data.stats import Normalizer
from tacbench.data.store import EpisodeRecord, EpisodeStore, StoreError

_LAZY = {
    "DatasetConfig": "tacbench.data.dataset",
    "WindowDataset": "tacbench.data.dataset",
    "ExportConfig": "tacbench.data.lerobot",
    "export_lerobot": "tacbench.data.lerobot",
    "InfoConfig": "tacbench.data.info",
    "dataset_info": "tacbench.data.info",
    "VideoConfig": "tacbench.data.video",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module = importlib.import_module(_LAZY[name])
        return getattr(module, {"export_lerobot": "run", "dataset_info": "run"}.get(name, name))
    raise AttributeError(f"module 'tacbench.data' has no attribute {name!r}")


__all__ = [
    "CollectConfig", "DatasetConfig", "EpisodeRecord", "EpisodeStore", "ExportConfig", "Feature", "FeatureSpec",
    "InfoConfig", "Normalizer", "StoreError", "VideoConfig", "WindowDataset", "collect", "dataset_info",
    "derive_seed", "export_lerobot", "run_expert_episode",
]
