"""The batched MoveJ solve gives, target by target, what the single solve gives (the final check relies on it)."""

from __future__ import annotations

import numpy as np

from smartweldd.config import Config
from smartweldd.errors import InfeasibleError
from smartweldd.kinematics import confdata, fk, quat_from_matrix
from smartweldd.movelist import RobTarget
from smartweldd.pipeline.interpolate import solve_target, solve_targets

CFG = Config()
MODEL = CFG.robot.model()


def _target(q: np.ndarray) -> RobTarget:
    T = fk(q, MODEL)
    c = confdata(q, MODEL)
    qw = quat_from_matrix(T[:3, :3])
    return RobTarget(tuple(float(x) for x in T[:3, 3]), tuple(float(x) for x in qw),  # type: ignore[arg-type]
                     (int(c[0]), int(c[1]), int(c[2]), int(c[3])))


def test_batched_answers_equal_the_single_solves_and_keep_the_unreachable_error() -> None:
    rng = np.random.default_rng(7)
    home = np.asarray(CFG.robot.home_deg, dtype=float)
    qs = home + rng.uniform(-40, 40, (6, 6))
    targets = [_target(q) for q in qs]
    far = RobTarget((2500.0, 0.0, 300.0), targets[0].quat_wxyz, targets[0].conf)
    targets.insert(3, far)
    seeds = np.vstack([home + rng.uniform(-10, 10, 6) for _ in targets])
    batched = solve_targets(targets, seeds, MODEL, move_indices=list(range(len(targets))))
    assert isinstance(batched[3], InfeasibleError)
    assert batched[3].problems[0].kind == "unreachable" and batched[3].problems[0].move_index == 3
    for k, (t, seed) in enumerate(zip(targets, seeds, strict=True)):
        if k == 3:
            continue
        single = solve_target(t, seed, MODEL, move_index=k)
        got = batched[k]
        assert isinstance(got, np.ndarray)
        np.testing.assert_allclose(got, single, atol=1e-9)
        # and it reaches the target on the branch its conf names
        np.testing.assert_allclose(fk(got, MODEL)[:3, 3], t.pos_mm, atol=1e-2)
