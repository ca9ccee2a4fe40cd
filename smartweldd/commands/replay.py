"""``smartweldd replay DEMO.mcap [--config FILE] [--param KEY=VALUE ...] [--publish [--rate X]]``.

Reprocess a recorded demonstration and say how the result differs from the move list recorded at the time:
moves added, removed, or moved by more than 0.1 mm / 0.1 deg (smartweldd.diagnostics.compare). Exit 0 when
equal, 1 when they differ, 2 on bad input (missing file, not an MCAP, an unknown ``--param`` key).

Parameters: by default the config recorded in the file with the pipeline parameters that produced its move
list (so a replay answers "does today's code still give the same program?"); ``--config FILE`` uses that file
instead; ``--param`` overrides single keys on top (``pipeline.filter_window_s=0.5`` or
``filter_window_s=0.5``).
The pattern is always the one recorded with the move list.

``--publish`` plays the recording back over Zenoh instead, at real speed or ``--rate X`` times faster, through
the daemon's own API (smartweldd.adapters.zenoh_api): the status transitions as recorded, the decimated live
TCP path while recording, and the recorded move list, under ``<prefix>/<cell-id>/`` - so an HMI can be
developed and tested without a robot. Commands other than get_status/get_movelist are refused (nothing moves).
"""

from __future__ import annotations

import argparse
import sys

from smartweldd.commands.arguments import replay_arguments as add_arguments  # noqa: F401  (the parser)
from smartweldd.diagnostics.compare import diff_movelists
from smartweldd.diagnostics.demofile import demo_config, open_demo
from smartweldd.errors import EXIT_DIFFERS, EXIT_OK, BadInputError, SmartweldError
from smartweldd.movelist import MoveList


def run(args: argparse.Namespace) -> int:
    demo = open_demo(args.demo)
    cfg = demo_config(demo, args.config, args.param)
    if args.publish:
        if not args.rate > 0:
            raise BadInputError(f"--rate must be positive, got {args.rate}")
        from smartweldd.diagnostics.playback import play

        play(demo, cfg, rate=args.rate, listen=args.listen, connect=args.connect, cell_id=args.cell_id,
             hold_s=args.hold, wait_hmi_s=args.wait_hmi)
        return EXIT_OK

    from smartweldd.pipeline.pattern import Pattern
    from smartweldd.pipeline.process import process

    if len(demo.t_s) == 0:
        raise BadInputError("the file holds no joint samples to reprocess", path=str(demo.path))
    recorded = None
    if demo.movelist is not None:
        recorded = MoveList.from_dict(demo.movelist, source=f"{demo.path} /demo/movelist")
    pattern = Pattern.from_dict(demo.pattern, source=f"{demo.path} /demo/processing pattern") \
        if demo.pattern is not None else Pattern.single()
    try:
        result = process(demo.recording(), pattern, cfg)
    except SmartweldError as exc:
        if recorded is None:
            print(f"replay: reprocessing fails as it did at the time: {exc}")
            return EXIT_OK
        print(f"replay: move list differs: reprocessing now fails ({type(exc).__name__}): {exc}")
        return EXIT_DIFFERS
    new = result.movelist
    if args.output:
        with open(args.output, "w", encoding="utf-8") as f:
            f.write(new.to_json())
    if recorded is None:
        print(f"replay: the file holds no move list (processing failed at the time: "
              f"{(demo.processing or {}).get('error')}); reprocessing now gives {len(new.moves)} moves")
        return EXIT_DIFFERS
    diff = diff_movelists(recorded, new, args.tol_mm, args.tol_deg)
    print(diff.render())
    if args.param:
        print("with " + " ".join(args.param), file=sys.stderr)
    return EXIT_OK if diff.equal else EXIT_DIFFERS
