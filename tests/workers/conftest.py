"""The worker tests share the coordinator tests' objectives and Ray fixture."""

import sys
from pathlib import Path

_COORD = str(Path(__file__).resolve().parents[1] / "coordinator")
if _COORD not in sys.path:
    sys.path.insert(0, _COORD)

from coord_support import ray_local  # noqa: E402,F401
