"""Pictures for docs/welding.md: the L test seam with stitch, weave and a tipped torch.

Run from the repository root: .venv/bin/python docs/make_welding_pictures.py (writes docs/img/welding-*.png).
"""
import sys
sys.path.insert(0, "tests")
from program_seams import open_l
from smartweldd.config import parse_config
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.program import build_program
from smartweldd.pipeline.weld import weld_program, with_walked_conf
from smartweldd.pipeline.torch import with_angles
from smartweldd.diagnostics.plots import plot_data_for_movelist, write_plots
import math
cases = {
    "stitch": {"weld": {"process": "arc", "stitch_bead_mm": 15.0, "stitch_gap_mm": 10.0}},
    "weave": {"weld": {"process": "arc", "weave": {"pattern": "zigzag", "width_mm": 5.0, "frequency_hz": 1.0},
              "segments": [{"segment": 2, "weave": {"pattern": "triangular", "width_mm": 5.0, "frequency_hz": 1.0,
                                                     "dwell_left_s": 0.2, "dwell_right_s": 0.2}}]}},
    "torch": {"torch": {"mode": "fixed", "work_angle_deg": 45.0, "travel_angle_deg": 10.0}},
}
for name, c in cases.items():
    cfg = parse_config(c, environ={})
    seam = open_l()
    if name == "torch":
        seam = with_angles(seam, [(math.radians(45), math.radians(10))] * len(seam.segments))
    ml = build_program(seam, Pattern.single(), cfg)
    w = weld_program(ml, cfg.weld)
    if w is not ml:
        ml = with_walked_conf(w, cfg, cfg.robot.model())
    if name == "torch":
        ml = type(ml)(ml.speed_mm_s, ml.direction, ml.home_joints_deg, ml.moves, {**ml.extras, "torch": {"mode": "fixed"}})
    d = plot_data_for_movelist(ml, cfg, f"welding.md: {name}")
    for f in write_plots(d, "docs/img", f"welding-{name}"):
        if not f.name.endswith(".trajectory.png"):
            f.unlink()  # only the trajectory picture is shown
