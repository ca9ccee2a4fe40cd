"""Diagnostics: compare move lists, draw demonstrations, summarise MCAP recordings.

``compare`` and ``summary`` are pure (values in, values/text out). ``plots`` needs matplotlib, the optional
extra ``plot``; it is imported only when a picture is drawn, so the daemon runs without it.
"""
