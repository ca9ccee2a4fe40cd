"""One MCAP file per demonstration: written while it happens, readable after a crash, replayable exactly.

Files. ``<data_dir>/<demo_id>.mcap.part`` while the demonstration is being written (zstd chunks, flushed about
once a second), renamed to ``<demo_id>.mcap`` by :meth:`DemoWriter.finish`. After a crash or a power cut the
``.part`` file holds everything up to its last flush; :func:`recover` (called by the daemon at start-up)
rewrites each leftover ``.part`` into a finished, indexed ``.mcap`` (marked ``recovered``).

Channels (all JSON, schema encoding ``jsonschema``; Foxglove's well-known types where they fit, in m, with the
official Foxglove JSON schemas embedded):

==========================  =========================  ==================================================
topic                       schema                     content
==========================  =========================  ==================================================
``/demo/meta``              ``smartweld.DemoMeta``     once at start: demo_id, cell_id, started_utc, version,
                                                       the full config (``Config.model_dump``), source
``/demo/joints``            ``smartweld.JointSample``  every raw sample: ``{t_s, q_deg[6], ctrl_ms}``
``/tf``                     ``foxglove.FrameTransform`` the torch (TCP, FK of each sample): base -> torch
``/cell/buttons``           ``smartweld.Button``       ``{t_s, button: up|down, pressed}``
``/cell/transitions``       ``smartweld.Transition``   ``{t_s, from, to, event, reason}``
``/log``                    ``foxglove.Log``           a human line per button, transition and note
``/demo/processing``        ``smartweld.Processing``   what reproduces the move list: ``{params, pattern,
                                                       ok, error, duration_s}`` (params = config.pipeline
                                                       dump incl. overrides; pattern = pattern dict or null)
``/demo/movelist``          ``smartweld.MoveList``     the move list dict (smartweldd.movelist JSON shape)
``/scene/program``          ``foxglove.SceneUpdate``   the program: lines coloured by move type (MoveL blue,
                                                       MoveJ red, MoveC green, as in the thesis Fig. 3.6)
``/demo/diagnostics``       ``smartweld.Diagnostics``  ``Seam.diagnostics`` (filtered path, segments, fitted
                                                       circles...), numpy arrays as lists
``/scene/diagnostics``      ``foxglove.SceneUpdate``   the filtered TCP path (grey), when diagnostics hold it
==========================  =========================  ==================================================

Readers (used by ``smartweldd replay|plot|inspect`` and ``load_recording``):

- :func:`read_recording(path) -> Recording <read_recording>`: the joint samples as a validated
  :class:`smartweldd.pipeline.recording.Recording` (``t_s`` from 0, ``q_deg``), for ``.mcap`` or ``.part``.
- :func:`read_demo(path) -> DemoLog <read_demo>`: everything: ``t_s``, ``q_deg``, ``ctrl_ms``, ``tcp_mm``
  (N, 3), ``tcp_quat_wxyz`` (N, 4), ``buttons`` [:class:`ButtonEvent`], ``transitions`` [:class:`Transition`],
  ``logs`` [:class:`LogLine`], ``movelist`` (dict or None: the last one written), ``diagnostics`` (dict or
  None), ``params`` (dict: the pipeline parameters that produced the move list), ``pattern`` (dict or None),
  ``processing`` (the last ``/demo/processing`` message), ``meta`` (the ``/demo/meta`` message),
  ``demo_id``, ``partial`` (read without an index: a ``.part`` or damaged file) and ``recovered``.
  ``DemoLog.recording()`` gives the Recording.

Replay reproduces the move list exactly with ``process(log.recording(), log.pattern, cfg)`` where ``cfg``
is the recorded config with ``pipeline`` replaced by ``log.params``.

Modules: :mod:`.schemas` (channels, schemas, message encoding), :mod:`.scenes` (the 3D scenes),
:mod:`.writer` (:class:`DemoWriter`), :mod:`.reader` (:func:`read_demo`, :func:`recover`).
"""

from smartweldd.adapters.mcap.reader import (
    ButtonEvent,
    DemoLog,
    LogLine,
    Transition,
    read_demo,
    read_recording,
    recover,
)
from smartweldd.adapters.mcap.scenes import MOVE_COLOURS, path_scene, program_scene
from smartweldd.adapters.mcap.schemas import LOG_LEVELS, PART, SCHEMAS, SUFFIX, TOPICS, jsonable
from smartweldd.adapters.mcap.writer import DemoWriter, McapSink, Tap

__all__ = [
    "LOG_LEVELS", "MOVE_COLOURS", "PART", "SCHEMAS", "SUFFIX", "TOPICS", "ButtonEvent", "DemoLog", "DemoWriter",
    "LogLine", "McapSink", "Tap", "Transition", "jsonable", "path_scene", "program_scene", "read_demo",
    "read_recording", "recover",
]
