"""The cell daemon (``smartweldd run``; docs/daemon.md), one part per job:

- :mod:`.core`: :class:`Daemon`, the TaskGroup, the lifecycle and the state machine; it turns the machine's
  actions into calls on the parts below;
- :mod:`.inputs`: the outside world into machine events (controller link events, HMI commands);
- :mod:`.recorder`: the demonstration's MCAP file, its joint samples and the live TCP path;
- :mod:`.commander`: the robot (upload, execute, home, abort) through one ordered command worker;
- :mod:`.processing`: the pipeline in the worker process, publishing the move list, the MCAP extras, plots;
- :mod:`.status`: the cell status (Zenoh, sd_notify, the log context);
- :mod:`.demo`, :mod:`.tasks`, :mod:`.metrics`: the data they share, background tasks and signals, figures.
"""

from smartweldd.daemon.core import Daemon, check_config
from smartweldd.daemon.metrics import Metrics

__all__ = ["Daemon", "Metrics", "check_config"]
