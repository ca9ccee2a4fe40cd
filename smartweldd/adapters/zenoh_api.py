"""The Zenoh HMI API, in three modules: :mod:`.zenoh_session` (session config, TLS, user/password, access
control), :mod:`.zenoh_server` (the daemon's :class:`ZenohApi`) and :mod:`.zenoh_client` (an HMI's
:class:`ZenohClient`). This module keeps the old import path working.
"""

from smartweldd.adapters.zenoh_client import ClientEvent, ZenohClient
from smartweldd.adapters.zenoh_commands import CommandHandler, RateLimiter
from smartweldd.adapters.zenoh_server import TOPIC_MODELS, ZenohApi
from smartweldd.adapters.zenoh_session import (
    ApiError,
    close_session,
    daemon_session_config,
    encoding,
    open_session,
    session_config,
)

__all__ = ["TOPIC_MODELS", "ApiError", "ClientEvent", "CommandHandler", "RateLimiter",
           "ZenohApi", "ZenohClient", "close_session", "daemon_session_config", "encoding", "open_session",
           "session_config"]
