"""Verdicts on the paper's claims: pure functions of measured numbers, with preconditions.

A claim such as "GPPO is brittle under noise" or "GPPO learns more slowly" says something only
when its premise holds: a team that never solved the task cannot lose it to noise, and a race
that neither model finished says nothing about who is faster. Each function here checks the
premise first and answers **inconclusive** (with the reason) when it fails, so that no claim
passes vacuously; only then does it test the claim itself (**yes** / **no**). Every verdict
carries the criterion it used, written from the same constants it tests, so the report and the
judgement cannot drift apart.

Nothing here trains, evaluates or reads files: ``tests/test_verdicts.py`` feeds hand-made
numbers. ``None`` or NaN for a number the verdict needs makes it inconclusive ("not measured").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

YES, NO, INCONCLUSIVE, NOT_JUDGED = "yes", "no", "inconclusive", "n/a"

# Thresholds, named so that the criteria printed in reports are built from them.
SOLVED_FRACTION = 0.9
"""het_mass is solved at this fraction of the light-agent-only script's return."""
SYMMETRIC_MAX = 1e-3
ASYMMETRIC_MIN = 0.1
NOISE_DROP_RATIO = 2.0
"""GPPO must lose more than this many times HetGPPO's return under noise ..."""
NOISE_DROP_MIN = 0.05
"""... and more than this fraction of the script's return (so float noise cannot pass)."""
SUCCESS_LEVEL = 0.9
"""Mean training success across seeds that counts as solving give_way (Fig. 4)."""
FRAMES_SLACK = 3.0
"""'About 20 iterations' is judged as reaching SUCCESS_LEVEL within this many times the paper's frames."""
SLOWER_FACTOR = 2.0
"""GPPO 'needs ~300 iterations' against HetGPPO's ~20: judged as later than this factor x HetGPPO's."""
NOISE_FREE_MIN = 0.8
"""Normalised reward at noise 0 (Fig. 5) or success at noise 0 (Fig. 7) that counts as working."""
HIGH_NOISE_SUCCESS_MIN = 0.1
CROSS_MIN = 0.5
"""Success over the last iterations that counts as crossing the passage (Fig. 6)."""
NEVER_MAX = 0.1
HORIZONTAL_MIN = 0.5
"""Rod angle measure (+1 horizontal, 0 vertical) above which a crossing counts as horizontal."""
TRAINING_NOISE = 0.2
HET_AT_NOISE_MIN, GPPO_AT_NOISE_MAX = 0.8, 0.4


@dataclass(frozen=True)
class Verdict:
    outcome: str
    """One of ``yes``, ``no``, ``inconclusive`` or ``n/a`` (not judged at this scale)."""
    criterion: str
    reason: str = ""
    """Why the verdict is inconclusive (the premise that failed)."""

    def __post_init__(self):
        if self.outcome not in (YES, NO, INCONCLUSIVE, NOT_JUDGED):
            raise ValueError(f"verdict outcome {self.outcome!r}")
        if self.outcome == INCONCLUSIVE and not self.reason:
            raise ValueError("an inconclusive verdict needs a reason")

    @property
    def label(self) -> str:
        """How the report table shows it."""
        if self.outcome == NO:
            return "**no**"
        if self.outcome == INCONCLUSIVE:
            return f"inconclusive — {self.reason}"
        if self.outcome == NOT_JUDGED:
            return f"n/a ({self.reason})" if self.reason else "n/a"
        return YES

    def not_judged(self, why: str) -> Verdict:
        return Verdict(NOT_JUDGED, self.criterion, why)


def judge(ok: bool, criterion: str) -> Verdict:
    return Verdict(YES if ok else NO, criterion)


def inconclusive(reason: str, criterion: str) -> Verdict:
    return Verdict(INCONCLUSIVE, criterion, reason)


def _missing(*values) -> bool:
    return any(v is None or (isinstance(v, float) and math.isnan(v)) for v in values)


def _solved(ret, reference) -> bool:
    # Written against |reference| so that a negative reference return still means "close to it".
    return ret >= reference - (1 - SOLVED_FRACTION) * abs(reference)


# --------------------------------------------------------------------------- Fig. 3 (het_mass)
def verdict_solves(ret: float, reference: float) -> Verdict:
    """A team solves het_mass: its noise-free return is close to the light-agent-only script's."""
    crit = f"noise-free return at least {SOLVED_FRACTION:.0%} of the light-agent-only script's on the same episodes"
    if _missing(ret, reference):
        return inconclusive("return not measured", crit)
    return judge(_solved(ret, reference), crit)


def verdict_gppo_symmetric(asymmetry_gppo: float) -> Verdict:
    """Structural: shared parameters force f1(a, b) = f2(b, a), trained or not."""
    crit = f"asymmetry < {SYMMETRIC_MAX:g} (0 = symmetric; a property of parameter sharing, trained or not)"
    if _missing(asymmetry_gppo):
        return inconclusive("asymmetry not measured", crit)
    return judge(asymmetry_gppo < SYMMETRIC_MAX, crit)


def verdict_hetgppo_asymmetric(asymmetry_het: float, het_return: float, reference: float) -> Verdict:
    """HetGPPO's field breaks the symmetry; an untrained HetGPPO does too, so it must solve het_mass."""
    crit = f"asymmetry > {ASYMMETRIC_MIN:g}, judged only once HetGPPO solves het_mass (random weights are asymmetric too)"
    if _missing(asymmetry_het, het_return, reference):
        return inconclusive("asymmetry or return not measured", crit)
    if not _solved(het_return, reference):
        return inconclusive(f"HetGPPO does not solve het_mass (return {het_return:.2f}, script {reference:.2f})", crit)
    return judge(asymmetry_het > ASYMMETRIC_MIN, crit)


def verdict_noise_breaks_gppo(gppo_clean: float, gppo_noisy: float, het_clean: float, het_noisy: float, reference: float) -> Verdict:
    """'±0.3 noise breaks GPPO but not HetGPPO': both must solve het_mass without noise first."""
    crit = (
        f"both solve het_mass noise-free ({SOLVED_FRACTION:.0%} of the script); then GPPO's return drop under noise "
        f"more than {NOISE_DROP_RATIO:g}x HetGPPO's and more than {NOISE_DROP_MIN:.0%} of the script's return"
    )
    if _missing(gppo_clean, gppo_noisy, het_clean, het_noisy, reference):
        return inconclusive("returns not measured", crit)
    failing = [m for m, r in (("GPPO", gppo_clean), ("HetGPPO", het_clean)) if not _solved(r, reference)]
    if failing:
        return inconclusive(f"{' and '.join(failing)} do{'es' * (len(failing) == 1)} not solve het_mass without noise", crit)
    drop_g, drop_h = gppo_clean - gppo_noisy, het_clean - het_noisy
    return judge(drop_g > NOISE_DROP_RATIO * max(drop_h, 0.0) and drop_g > NOISE_DROP_MIN * abs(reference), crit)


# --------------------------------------------------------------------------- Fig. 4 (give_way training)
def verdict_hetgppo_learns_fast(first_frames: float | None, horizon_frames: float, paper_frames: float) -> Verdict:
    """'HetGPPO solves give_way in ~20 iterations', judged in frames against the paper's.

    ``first_frames``: frames at the first iteration whose mean success reached SUCCESS_LEVEL (None:
    never); ``horizon_frames``: frames the runs trained for; ``paper_frames``: the paper's ~20
    iterations in frames. A run that stopped before FRAMES_SLACK x the paper's frames without
    getting there cannot say "no".
    """
    budget = FRAMES_SLACK * paper_frames
    crit = f"mean success across seeds reaches {SUCCESS_LEVEL:g} within {FRAMES_SLACK:g}x the paper's frames ({budget / 1e6:.2g} M)"
    if first_frames is not None:
        return judge(first_frames <= budget, crit)
    if horizon_frames < budget:
        return inconclusive(
            f"the runs stopped at {horizon_frames / 1e6:.2g} M frames, before {budget / 1e6:.2g} M, without reaching it", crit
        )
    return judge(False, crit)


def verdict_gppo_slower(first_het: int | None, first_gppo: int | None, horizon: int) -> Verdict:
    """'GPPO needs ~300 iterations' (HetGPPO ~20): judged only once HetGPPO has solved the task.

    Iterations of both models hold the same frames (one config), so iterations compare them.
    A GPPO that got there while HetGPPO did not contradicts the claim outright: "no".
    """
    crit = f"HetGPPO reaches mean success {SUCCESS_LEVEL:g}; GPPO does so later than {SLOWER_FACTOR:g}x HetGPPO's iteration, or not at all"
    if first_het is None and first_gppo is not None:
        return judge(False, crit)
    if first_het is None:
        return inconclusive(f"HetGPPO did not reach {SUCCESS_LEVEL:g} within {horizon} iterations, so there is no pace to compare", crit)
    if first_gppo is not None:
        return judge(first_gppo > SLOWER_FACTOR * first_het, crit)
    if horizon <= SLOWER_FACTOR * first_het:
        return inconclusive(f"the runs stopped at iteration {horizon}, before {SLOWER_FACTOR:g}x HetGPPO's {first_het}", crit)
    return judge(True, crit)


# --------------------------------------------------------------------------- Fig. 5 (deployment noise)
def _noise_free_premise(gppo_clean, het_clean, crit) -> Verdict | None:
    if _missing(gppo_clean, het_clean):
        return inconclusive("normalised reward at noise 0 not measured (no normalisation map)", crit)
    failing = [f"{m} {v:.2f}" for m, v in (("GPPO", gppo_clean), ("HetGPPO", het_clean)) if v < NOISE_FREE_MIN]
    if failing:
        return inconclusive(
            f"not both working without noise (normalised reward at noise 0: {', '.join(failing)} < {NOISE_FREE_MIN:g})", crit
        )
    return None


def verdict_degrades_less(gppo_clean: float, het_clean: float, gppo_high: float, het_high: float) -> Verdict:
    """'HetGPPO degrades less than GPPO': both teams must work without noise (normalised ~1)."""
    crit = (
        f"both at normalised reward >= {NOISE_FREE_MIN:g} at noise 0; then HetGPPO's drop to its mean over noise >= 1 smaller than GPPO's"
    )
    premise = _noise_free_premise(gppo_clean, het_clean, crit)
    if premise is not None:
        return premise
    if _missing(gppo_high, het_high):
        return inconclusive("normalised reward at high noise not measured", crit)
    return judge(het_clean - het_high < gppo_clean - gppo_high, crit)


def verdict_high_noise_success(gppo_clean: float, het_clean: float, gppo_success: float, het_success: float) -> Verdict:
    """'HetGPPO still completes give_way ~20 % of the time at high noise': both must work noise-free."""
    crit = (
        f"both at normalised reward >= {NOISE_FREE_MIN:g} at noise 0; then HetGPPO's success over noise >= 1 at least "
        f"{HIGH_NOISE_SUCCESS_MIN:g} and above GPPO's"
    )
    premise = _noise_free_premise(gppo_clean, het_clean, crit)
    if premise is not None:
        return premise
    if _missing(gppo_success, het_success):
        return inconclusive("success at high noise not measured", crit)
    return judge(het_success >= HIGH_NOISE_SUCCESS_MIN and het_success > gppo_success, crit)


# --------------------------------------------------------------------------- Fig. 6 (joint_passage_size)
def verdict_hetgppo_crosses(het_final: float) -> Verdict:
    crit = f"HetGPPO's success over the last 5 iterations >= {CROSS_MIN:g}"
    if _missing(het_final):
        return inconclusive("success not measured", crit)
    return judge(het_final >= CROSS_MIN, crit)


def _crossing_premise(het_final: float, crit: str) -> Verdict | None:
    """Claims about how the passage is crossed need HetGPPO to cross it at all."""
    if _missing(het_final):
        return inconclusive("success not measured", crit)
    if het_final < CROSS_MIN:
        return inconclusive(f"HetGPPO does not cross (final success {het_final:.2f})", crit)
    return None


def verdict_gppo_never_crosses(het_final: float, gppo_best: float) -> Verdict:
    """'GPPO never crosses': judged only when HetGPPO crosses (else the task may just be unlearnt)."""
    crit = f"HetGPPO crosses (final success >= {CROSS_MIN:g}); then GPPO's best iteration below {NEVER_MAX:g}"
    premise = _crossing_premise(het_final, crit)
    if premise is not None:
        return premise
    if _missing(gppo_best):
        return inconclusive("success not measured", crit)
    return judge(gppo_best < NEVER_MAX, crit)


def verdict_crosses_horizontally(het_final: float, het_rot: float | None) -> Verdict:
    """'Each robot through its own gap': ``passed`` alone cannot show it, the rod's angle can.

    ``het_rot``: HetGPPO's rod-angle measure (+1 horizontal, the heterogeneous crossing; 0
    vertical, one robot after the other through the big gap).
    """
    crit = f"HetGPPO crosses (final success >= {CROSS_MIN:g}); then its rod-angle measure >= {HORIZONTAL_MIN:g} (+1 horizontal, 0 vertical)"
    premise = _crossing_premise(het_final, crit)
    if premise is not None:
        return premise
    if het_rot is None or _missing(het_rot):
        return inconclusive("no rod-angle metric in metrics.csv", crit)
    return judge(het_rot >= HORIZONTAL_MIN, crit)


# --------------------------------------------------------------------------- Fig. 7 (training noise)
def verdict_both_solve_noise_free(gppo_success: float | None, het_success: float | None) -> Verdict:
    crit = f"both success after training >= {NOISE_FREE_MIN:g} at training noise 0"
    if gppo_success is None or het_success is None or _missing(gppo_success, het_success):
        return inconclusive("runs at training noise 0 missing", crit)
    return judge(min(gppo_success, het_success) >= NOISE_FREE_MIN, crit)


def verdict_training_noise(gppo_clean: float | None, het_clean: float | None, gppo_noisy: float | None, het_noisy: float | None) -> Verdict:
    """'At noise 0.2 HetGPPO > 80 %, GPPO < 40 %': both must solve the task at noise 0 first."""
    crit = (
        f"both >= {NOISE_FREE_MIN:g} at noise 0; then at noise {TRAINING_NOISE:g} HetGPPO > {HET_AT_NOISE_MIN:g} "
        f"and GPPO < {GPPO_AT_NOISE_MAX:g} (the paper's thresholds)"
    )
    if gppo_clean is None or het_clean is None or _missing(gppo_clean, het_clean):
        return inconclusive("runs at training noise 0 missing", crit)
    failing = [f"{m} {v:.2f}" for m, v in (("GPPO", gppo_clean), ("HetGPPO", het_clean)) if v < NOISE_FREE_MIN]
    if failing:
        return inconclusive(f"not both solving the task at noise 0 ({', '.join(failing)} < {NOISE_FREE_MIN:g})", crit)
    if gppo_noisy is None or het_noisy is None or _missing(gppo_noisy, het_noisy):
        return inconclusive(f"no runs at training noise {TRAINING_NOISE:g}", crit)
    return judge(het_noisy > HET_AT_NOISE_MIN and gppo_noisy < GPPO_AT_NOISE_MAX, crit)


# --------------------------------------------------------------------------- Fig. 8 (deployment)
def verdict_ideal_within(gppo_done: int, het_done: int, runs: int, seconds: float = 15.0) -> Verdict:
    crit = f"all {runs} runs of both models complete within {seconds:g} s"
    return judge(gppo_done == runs and het_done == runs, crit)


def verdict_real_like(gppo_ideal: int, het_ideal: int, gppo_real: int, het_real: int, runs: int) -> Verdict:
    """'Under real-world conditions GPPO fails often, HetGPPO does not': both must succeed ideally first.

    A GPPO team that already fails in ideal simulation shows nothing about brittleness to the
    real world; arguments are runs completed within 60 s.
    """
    crit = f"both complete all {runs} runs within 60 s in ideal simulation; then real-like: HetGPPO all runs, GPPO fewer"
    failing = [f"{m} {k}/{runs}" for m, k in (("GPPO", gppo_ideal), ("HetGPPO", het_ideal)) if k < runs]
    if failing:
        return inconclusive(f"not every ideal run completed ({', '.join(failing)}), so real-like failures show no brittleness", crit)
    return judge(het_real == runs and gppo_real < runs, crit)
