"""The CyberOctopus simulator: batched Cosserat rods (numba), muscles, suckers, contact."""

from pathlib import Path as _Path

from sim._nbcache import clear_if_sources_changed as _clear_if_sources_changed

# numba validates a cached kernel by its own file only; clear the cache when any
# file of the package changed (sim._nbcache)
_clear_if_sources_changed(_Path(__file__).parent)
