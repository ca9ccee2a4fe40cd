"""Calibrate the confidence verdict as a classifier of wrong vs correct programs (issue 8).

``collect``: run our pipeline on benchmark cases (one operator model, some run seeds), score each program
(:mod:`smartweldd.bench.scoring`) and keep, per case, whether it is correct and the per-segment review
evidence (:func:`smartweldd.pipeline.review.review_evidence`). ``rates``: how many wrong programs the verdict
of a given :class:`~smartweldd.pipeline.tuning.Tuning` flags, and how many correct ones. ``fit``: the
classifier's weights (noisy-OR logistic regression over the segments of each case) and the doubt threshold
that flags at most ``--max-false`` of the correct programs.

Held-out discipline: ``fit`` is run on operator model A's seeds only; model B and a fresh A seed are only
``collect``-ed and scored with ``rates`` afterwards (docs/accuracy.md says which seeds).

    python -m smartweldd.bench.review_calibration collect --operator A --seeds 1 2 3 4 7 8 9 10 11 12 13 14 -o at.jsonl
    python -m smartweldd.bench.review_calibration fit at.jsonl --l2 0.1 --max-false 0.04
    python -m smartweldd.bench.review_calibration rates a5.jsonl b1.jsonl
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import sys
from pathlib import Path
from typing import Any

from smartweldd.bench.cases import CaseSpec, build_case, case_specs
from smartweldd.bench.scoring import score
from smartweldd.config import Config
from smartweldd.errors import SmartweldError
from smartweldd.pipeline.pattern import Pattern
from smartweldd.pipeline.process import ProcessInfeasibleError, ProcessResult, checked_result, program_for_demo
from smartweldd.pipeline.review import (
    FEATURES,
    SegmentEvidence,
    doubt_probability,
    features,
    structural_doubt,
    verdict,
)
from smartweldd.pipeline.tuning import DEFAULT, Tuning


def _extract(rec: Any, cfg: Config) -> tuple[Any, Any, Any]:
    """:func:`~smartweldd.pipeline.extract.extract_seam`'s stages, keeping the objects the verdict looks at
    (so ``--dump`` can store them and ``evidence`` can rerun the verdict without the extraction)."""
    from smartweldd.pipeline import extract as ex
    from smartweldd.pipeline.tuning import tuning_from_config

    model = cfg.robot.model()
    tun = tuning_from_config(cfg.pipeline)
    tr = ex.track_tool(rec, tun, model)
    st = ex.cut_stretches(tr, tun, rec.source)
    seg = ex.segment_stretches(tr, st, tun)
    fs = ex.fit_and_review(tr, st, seg, tun)
    return tr, fs, ex.seam_of(rec, tr, fs)


def _one(job: tuple[int, CaseSpec, str | None]) -> dict[str, Any]:

    run_seed, spec, dump = job
    cfg = Config()
    case = build_case(spec)
    truth = case.truth
    row: dict[str, Any] = {"run_seed": run_seed, "name": spec.name, "operator": spec.operator, "seed": spec.seed,
                           "skill": spec.skill, "family": spec.family, "rate_hz": spec.rate_hz}
    fs = tr = None
    try:
        try:
            # process(), stage by stage (the same calls in the same order), keeping the extraction's objects
            tr, fs, seam = _extract(case.recording, cfg)
            pattern = Pattern.from_dict({"workpieces": truth["pattern"]})
            seam, ml, report, _ = program_for_demo(seam, case.recording.q_deg, pattern, cfg, cfg.robot.model())
            res = checked_result(ProcessResult(seam, ml, report))
            ok = True
        except ProcessInfeasibleError as exc:
            res, ok = exc.result, False
        s = score(res.movelist, truth, ok and res.report.ok)
        row.update(correct=s.correct, failed=s.failed(), evidence=res.seam.diagnostics.get("review_evidence", []),
                   review=len(res.movelist.review), max_dev_mm=float(s.max_dev_mm), reasons=s.reasons[:8])
    except SmartweldError as exc:  # no program: wrong, and it says why (not silent)
        row.update(correct=False, failed=["error"], evidence=[], review=0, error=str(exc))
    if dump is not None and fs is not None and tr is not None:
        import gzip
        import pickle

        with gzip.open(Path(dump) / f"{run_seed}_{spec.name}.pkl.gz", "wb", compresslevel=3) as f:
            pickle.dump({"row": row, "tr": tr, "fitted": fs, "truth": truth}, f, protocol=5)
    return row


def collect(operator: str, seeds: list[int], n: int, jobs: int, out: Path, dump: Path | None = None) -> None:
    if dump is not None:
        dump.mkdir(parents=True, exist_ok=True)
    specs = [(seed, s, None if dump is None else str(dump)) for seed in seeds for s in case_specs(n, seed, operator)]
    with out.open("w", encoding="utf-8") as f, mp.get_context("fork").Pool(max(1, min(2, jobs))) as pool:
        for i, row in enumerate(pool.imap(_one, specs, chunksize=2)):
            f.write(json.dumps(row) + "\n")
            f.flush()
            if (i + 1) % 40 == 0:
                print(f"{i + 1}/{len(specs)}", file=sys.stderr)


def _reevidence_one(path: str) -> dict[str, Any]:
    import gzip
    import pickle

    from smartweldd.pipeline import extract as ex
    from smartweldd.pipeline.review import review_evidence

    with gzip.open(path, "rb") as g:
        d = pickle.load(g)  # our own dump, written by collect
    fs, tr, row = d["fitted"], d["tr"], d["row"]
    inp = ex._review_inputs(tr, fs.segmentation, fs.model, fs.geometry)
    row["evidence"] = [e.to_dict() for e in review_evidence(inp, fs.stretches, DEFAULT)]
    return dict(row)


def reevidence(dump: Path, out: Path, jobs: int = 1) -> None:
    """The review evidence of every case stored by ``collect --dump``, recomputed by the current
    :mod:`smartweldd.pipeline.review` on the stored extraction (which does not change): the verdict's
    evidence can be iterated on without rerunning the pipeline."""
    paths = [str(p) for p in sorted(dump.glob("*.pkl.gz"))]
    with out.open("w", encoding="utf-8") as f, mp.get_context("fork").Pool(max(1, min(2, jobs))) as pool:
        for row in pool.imap(_reevidence_one, paths, chunksize=8):
            f.write(json.dumps(row) + "\n")


def load(paths: list[Path]) -> list[dict[str, Any]]:
    return [json.loads(line) for p in paths for line in p.read_text(encoding="utf-8").splitlines() if line]


def flagged(row: dict[str, Any], tun: Tuning) -> bool:
    if row.get("error"):
        return True  # no program at all: the operator is told (exit 2 with the reason)
    return bool(verdict([SegmentEvidence(**e) for e in row["evidence"]], tun))


def rates(rows: list[dict[str, Any]], tun: Tuning) -> tuple[int, int, int, int]:
    """(wrong flagged, wrong, correct flagged, correct)."""
    wrong = [r for r in rows if not r["correct"]]
    right = [r for r in rows if r["correct"]]
    return (sum(flagged(r, tun) for r in wrong), len(wrong), sum(flagged(r, tun) for r in right), len(right))


def _matrices(rows: list[dict[str, Any]]) -> tuple[list[Any], Any]:
    """Per case the (segments, features) matrix, and the wrong-program labels."""
    import numpy as np

    X = [np.array([features(SegmentEvidence(**e)) for e in r["evidence"]]).reshape(-1, len(FEATURES))
         for r in rows]
    return X, np.array([not r["correct"] for r in rows], dtype=float)


def fit(rows: list[dict[str, Any]], l2: float = 1.0, use: tuple[str, ...] | None = None) -> tuple[Any, float]:
    """Noisy-OR logistic regression: a case's program is wrong unless no segment makes it wrong,
    ``P(wrong) = 1 - prod_k (1 - sigmoid(w . x_k + b))``; maximum likelihood with an L2 penalty ``l2`` on w
    (few wrong cases: keep the weights small), and no weight below zero. Cases without a program are left
    out (they are never silent: exit 2 with the reason). ``use``: the features that may get a weight (the
    others stay at 0; None: all)."""
    import numpy as np
    from scipy.optimize import minimize

    rows = [r for r in rows if not r.get("error") and r["evidence"]]
    X, y = _matrices(rows)
    Xc = np.vstack(X)
    owner = np.concatenate([np.full(len(x), i) for i, x in enumerate(X)])
    nf = Xc.shape[1]

    def nll(theta: Any) -> tuple[float, Any]:
        w, b = theta[:nf], theta[nf]
        z = Xc @ w + b
        log1mp = -np.logaddexp(0.0, z)              # log(1 - p_k)
        p = 1.0 / (1.0 + np.exp(-z))
        S = np.bincount(owner, log1mp, minlength=len(X))  # log P(correct) per case
        S = np.minimum(S, -1e-12)
        log_wrong = np.log(-np.expm1(S))
        loss = -float(np.sum(y * log_wrong + (1 - y) * S)) + l2 * float(w @ w)
        # d loss / d S_case, then chain to each segment: d S / d z_k = -p_k
        dS = -(y * (-np.exp(S) / -np.expm1(S)) + (1 - y))
        dz = dS[owner] * (-p)
        grad = np.concatenate([Xc.T @ dz + 2 * l2 * w, [dz.sum()]])
        return loss, grad

    theta0 = np.zeros(nf + 1)
    theta0[nf] = -4.0
    # every feature grows with the doubt, so no weight may be negative: more evidence against a segment never
    # makes it look safer (without this, features that merely correlate with easy cases on model A, such as
    # a long line's split gain, get negative weights that need not hold for other operators)
    bounds = [(0.0, None) if use is None or f in use else (0.0, 0.0) for f in FEATURES] + [(None, None)]
    res = minimize(nll, theta0, jac=True, method="L-BFGS-B", bounds=bounds)
    return res.x[:nf], float(res.x[nf])


def structurally_flagged(row: dict[str, Any], tun: Tuning) -> bool:
    """Flagged by a sliver or a structural check (:func:`~smartweldd.pipeline.review.structural_doubt`),
    whatever the classifier says."""
    evs = [SegmentEvidence(**e) for e in row["evidence"]]
    return bool(row.get("error")) or any(ev.length_mm < tun.sliver_mm or structural_doubt(ev, tun) for ev in evs)


def threshold_for(rows: list[dict[str, Any]], tun: Tuning, max_false: float) -> float:
    """The lowest segment doubt at which at most ``max_false`` of the correct programs get flagged, counting
    those the structural checks flag already (above 1: the classifier flags nothing)."""
    import numpy as np

    right = [r for r in rows if r["correct"]]
    left = [r for r in right if not structurally_flagged(r, tun)]
    pmax = np.sort([max((doubt_probability(SegmentEvidence(**e), tun) for e in r["evidence"]), default=0.0)
                    for r in left])[::-1]
    k = int(np.floor(max_false * len(right))) - (len(right) - len(left))
    if k < 0:
        return 1.5
    return float(np.nextafter(pmax[k], 1.0)) if k < len(pmax) else 0.0


def fitted_tuning(rows: list[dict[str, Any]], l2: float, max_false: float,
                  use: tuple[str, ...] | None = None) -> Tuning:
    # the classifier learns the wrong programs the structural checks miss (and every correct one)
    w, b = fit([r for r in rows if r["correct"] or not structurally_flagged(r, DEFAULT)], l2, use)
    tun = dataclasses.replace(DEFAULT, review_weights=tuple(round(float(x), 3) for x in w), review_bias=round(b, 3))
    # not rounded: with well-separated classes the doubts of correct programs can be far below 1e-4
    return dataclasses.replace(tun, review_p=threshold_for(rows, tun, max_false))


def cross_validate(rows: list[dict[str, Any]], l2: float, max_false: float,
                   use: tuple[str, ...] | None = None) -> tuple[int, int, int, int]:
    """Leave one run seed out: fit on the others, count on the one left out (summed over seeds)."""
    groups: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(int(r["run_seed"]), []).append(r)
    tot = [0, 0, 0, 0]
    for seed, held in groups.items():
        tun = fitted_tuning([r for s, g in groups.items() if s != seed for r in g], l2, max_false, use)
        tot = [a + b for a, b in zip(tot, rates(held, tun), strict=True)]
    return tot[0], tot[1], tot[2], tot[3]


def _pct(k: int, n: int) -> str:
    return f"{k}/{n} ({100.0 * k / n:.0f} %)" if n else "-"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m smartweldd.bench.review_calibration")
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("--operator", default="A")
    c.add_argument("--seeds", type=int, nargs="+", default=[1])
    c.add_argument("--cases", type=int, default=120)
    c.add_argument("--jobs", type=int, default=2)
    c.add_argument("-o", "--out", type=Path, required=True)
    c.add_argument("--dump", type=Path, default=None,
                   help="also store each case's extraction objects here (for `evidence`, offline)")
    s = sub.add_parser("fit")
    s.add_argument("files", type=Path, nargs="+")
    s.add_argument("--max-false", type=float, default=0.04)
    s.add_argument("--l2", type=float, default=0.1)
    s.add_argument("--features", nargs="+", choices=FEATURES, default=None,
                   help="only these features may get a weight (default: all)")
    e = sub.add_parser("evidence")
    e.add_argument("dump", type=Path)
    e.add_argument("-o", "--out", type=Path, required=True)
    e.add_argument("--jobs", type=int, default=2)
    r = sub.add_parser("rates")
    r.add_argument("files", type=Path, nargs="+")
    a = ap.parse_args(argv)
    if a.cmd == "collect":
        collect(a.operator, a.seeds, a.cases, a.jobs, a.out, a.dump)
        return 0
    if a.cmd == "evidence":
        reevidence(a.dump, a.out, a.jobs)
        return 0
    if a.cmd == "fit":
        rows = load(a.files)
        use = None if a.features is None else tuple(a.features)
        for l2 in (0.1, 1.0, 10.0):
            cv = cross_validate(rows, l2, a.max_false, use)
            print(f"l2 {l2}: leave-one-seed-out wrong flagged {_pct(cv[0], cv[1])}, correct flagged "
                  f"{_pct(cv[2], cv[3])}")
        tun = fitted_tuning(rows, a.l2, a.max_false, use)
        print(f"review_weights = {tun.review_weights}  # {', '.join(FEATURES)}")
        print(f"review_bias = {tun.review_bias}")
        print(f"review_p = {tun.review_p}")
        rt = rates(rows, tun)
        print(f"on the fitted cases: wrong flagged {_pct(rt[0], rt[1])}, correct flagged {_pct(rt[2], rt[3])}")
        return 0
    for p in a.files:
        rt = rates(load([p]), DEFAULT)
        print(f"{p}: wrong flagged {_pct(rt[0], rt[1])}, correct flagged {_pct(rt[2], rt[3])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
