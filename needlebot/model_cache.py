"""Old import path of the model cache; it lives in :mod:`needlebot.experiment.modelstore`."""

from needlebot.experiment.modelstore import CACHE_ENV, cache_dir, cache_root

__all__ = ["CACHE_ENV", "cache_dir", "cache_root"]
