"""The old home of the demonstration file code, now :mod:`smartweldd.adapters.mcap`; kept as an alias so
existing imports (``from smartweldd.adapters.mcap_log import read_demo``) keep working."""

from smartweldd.adapters.mcap import *  # noqa: F403
from smartweldd.adapters.mcap import __all__  # noqa: F401
