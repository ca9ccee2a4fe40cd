"""The benchmark's cases: seeded demonstrations covering every seam family, skill, rate and pattern kind.

Case i of a run with seed S is fully determined by (S, i): family, skill and rate cycle so that the first 72
cases hold every (family, skill, rate) combination once; patterns cycle through one workpiece, rows of two and
three, copies rotated by +-90 and 180 deg, by an arbitrary angle, and mixes of three.
"""

from __future__ import annotations

from dataclasses import dataclass

from smartweldd.sim.demo import OPERATORS, RATES_HZ, Case, make_case
from smartweldd.sim.operator import SKILLS
from smartweldd.sim.seams import FAMILIES

#: pattern styles (smartweldd.sim.demo.make_pattern) in the order the cases use them; "single" twice as often
PATTERN_CYCLE = ("single", "row2", "rot90", "single", "row3", "rot-90", "rot180", "rot_any", "mixed3")


@dataclass(frozen=True)
class CaseSpec:
    index: int
    family: str
    skill: str
    rate_hz: float
    seed: int
    pattern: str
    operator: str = "A"

    @property
    def name(self) -> str:
        # model A keeps the names (and seeds) it always had; model B's cases start with "B"
        tag = "b" if self.operator == "A" else "B"
        return f"{tag}{self.index:03d}_{self.family}_{self.skill}_{int(self.rate_hz)}Hz_{self.pattern}"


def case_seed(seed: int, i: int, operator: str = "A") -> int:
    """The demonstration seed of case i: model B's cases draw their own seeds (never A's)."""
    return seed * 100003 + i * 7919 if operator == "A" else seed * 100019 + i * 7907 + 3


def case_specs(n: int = 120, seed: int = 1, operator: str = "A") -> list[CaseSpec]:
    """n cases for run seed ``seed`` and operator model ``operator`` (same families, skills, rates and
    patterns for both models)."""
    if operator not in OPERATORS:
        raise ValueError(f"unknown operator model {operator!r}; known: {', '.join(OPERATORS)}")
    out = []
    nf, ns, nr = len(FAMILIES), len(SKILLS), len(RATES_HZ)
    for i in range(n):
        fam = FAMILIES[i % nf]
        skill = SKILLS[(i // nf) % ns]
        rate = RATES_HZ[(i // (nf * ns) + i % nr) % nr]
        pattern = PATTERN_CYCLE[i % len(PATTERN_CYCLE)]
        out.append(CaseSpec(i, fam, skill, rate, case_seed(seed, i, operator), pattern, operator))
    return out


def build_case(spec: CaseSpec) -> Case:
    return make_case(spec.family, spec.seed, spec.skill, spec.rate_hz, pattern=spec.pattern,
                     operator=spec.operator)
