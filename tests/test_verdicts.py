"""Verdicts on the paper's claims: pure functions of numbers, so every outcome is tested by hand.

For every verdict function: numbers where the premise and the claim hold (yes), where the
premise holds but the claim fails (no), and, for a claim with a premise, numbers where the
premise fails, which must give "inconclusive" with a reason, never "yes".
"""

import inspect
import math

import pytest

from hetmarl.analysis import verdicts as V

NAN = math.nan

# name: (yes-args, no-args, [inconclusive-args, ...]); the inconclusive cases are chosen so that
# the claim itself would hold if the premise were ignored, so a vacuous "yes" cannot slip through.
CASES = {
    "verdict_solves": ((9.5, 10.0), (8.0, 10.0), [(NAN, 10.0)]),
    "verdict_gppo_symmetric": ((1e-7,), (0.3,), [(NAN,)]),
    # Random weights are asymmetric too: an asymmetric field of a team that does not solve the task is no evidence.
    "verdict_hetgppo_asymmetric": ((0.6, 9.5, 10.0), (0.01, 9.5, 10.0), [(0.6, 2.0, 10.0), (NAN, 9.5, 10.0)]),
    # GPPO that never solved het_mass "loses" a lot under noise without being brittle.
    "verdict_noise_breaks_gppo": (
        (9.5, 5.0, 9.8, 9.7, 10.0),
        (9.5, 9.4, 9.8, 9.7, 10.0),
        [(3.0, -5.0, 9.8, 9.7, 10.0), (9.5, 5.0, 3.0, 2.9, 10.0), (NAN, 5.0, 9.8, 9.7, 10.0)],
    ),
    "verdict_hetgppo_learns_fast": ((1.2e6, 1.8e6, 0.6e6), (2.4e6, 3.0e6, 0.6e6), [(None, 1.2e6, 0.6e6)]),
    # HetGPPO never solved it: GPPO "not reaching it either" must not read as "GPPO is slower".
    "verdict_gppo_slower": ((20, 300, 400), (20, 30, 60), [(None, None, 60), (20, None, 30)]),
    "verdict_degrades_less": ((0.95, 1.0, 0.2, 0.6), (0.95, 1.0, 0.6, 0.2), [(0.5, 1.0, 0.0, 0.9), (NAN, NAN, 0.0, 0.9)]),
    "verdict_high_noise_success": ((0.9, 1.0, 0.0, 0.2), (0.9, 1.0, 0.0, 0.05), [(0.3, 1.0, 0.0, 0.2), (0.9, 0.1, 0.0, 0.2)]),
    "verdict_hetgppo_crosses": ((0.9,), (0.2,), [(NAN,)]),
    # Neither crosses: "GPPO never crosses" would be vacuous.
    "verdict_gppo_never_crosses": ((0.9, 0.0), (0.9, 0.5), [(0.1, 0.0), (NAN, 0.0)]),
    "verdict_crosses_horizontally": ((0.9, 0.95), (0.9, 0.05), [(0.1, 0.95), (0.9, None), (0.9, NAN)]),
    "verdict_both_solve_noise_free": ((0.9, 0.95), (0.5, 0.95), [(None, 0.9)]),
    "verdict_training_noise": ((0.9, 0.95, 0.3, 0.85), (0.9, 0.95, 0.6, 0.85), [(0.5, 0.95, 0.1, 0.9), (0.9, 0.95, None, None)]),
    "verdict_ideal_within": ((10, 10, 10), (9, 10, 10), []),
    # GPPO already fails every ideal run: failing real-like runs show no brittleness (an old report said "yes" here).
    "verdict_real_like": ((10, 10, 5, 10, 10), (10, 10, 10, 10, 10), [(0, 10, 0, 10, 10), (10, 7, 5, 10, 10)]),
}


def test_every_verdict_function_has_cases():
    functions = {name for name, f in inspect.getmembers(V, inspect.isfunction) if name.startswith("verdict_")}
    assert functions == set(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_yes_when_premise_and_claim_hold(name):
    v = getattr(V, name)(*CASES[name][0])
    assert v.outcome == V.YES and v.label == "yes" and v.criterion


@pytest.mark.parametrize("name", sorted(CASES))
def test_no_when_premise_holds_but_claim_fails(name):
    v = getattr(V, name)(*CASES[name][1])
    assert v.outcome == V.NO and v.label == "**no**"


@pytest.mark.parametrize("name, args", [(n, a) for n, (_, _, inc) in sorted(CASES.items()) for a in inc])
def test_inconclusive_never_yes_when_premise_fails_or_numbers_are_missing(name, args):
    v = getattr(V, name)(*args)
    assert v.outcome == V.INCONCLUSIVE and v.reason
    assert v.label == f"inconclusive — {v.reason}"


def test_reasons_name_the_failed_premise():
    assert "GPPO 0/10" in V.verdict_real_like(0, 10, 0, 10, 10).reason
    assert "HetGPPO" in V.verdict_gppo_slower(None, None, 60).reason and "60" in V.verdict_gppo_slower(None, None, 60).reason
    assert "GPPO 0.50" in V.verdict_degrades_less(0.5, 1.0, 0.0, 0.9).reason
    never = V.verdict_gppo_never_crosses(0.1, 0.0).reason
    assert "HetGPPO does not cross" in never and "0.10" in never


def test_gppo_reaching_first_refutes_gppo_slower_even_without_hetgppo():
    # HetGPPO not solved but GPPO solved: the claim "GPPO needs far longer" is contradicted, not untestable.
    assert V.verdict_gppo_slower(None, 40, 60).outcome == V.NO


def test_solves_is_relative_to_the_size_of_a_negative_reference():
    assert V.verdict_solves(-10.5, -10.0).outcome == V.YES  # within 10 % of |reference|
    assert V.verdict_solves(-12.0, -10.0).outcome == V.NO


def test_boundaries_are_the_stated_thresholds():
    assert V.verdict_hetgppo_learns_fast(1.8e6, 1.8e6, 0.6e6).outcome == V.YES  # exactly 3x the paper's frames
    assert V.verdict_hetgppo_learns_fast(None, 1.8e6, 0.6e6).outcome == V.NO  # trained the full 3x and never got there
    assert V.verdict_gppo_slower(20, 40, 400).outcome == V.NO  # exactly 2x is not "later than 2x"
    assert V.verdict_gppo_slower(20, None, 40).outcome == V.INCONCLUSIVE  # stopped exactly at 2x: GPPO could reach it next
    assert V.verdict_training_noise(0.8, 0.8, 0.39, 0.81).outcome == V.YES


def test_verdict_labels_and_smoke():
    v = V.verdict_hetgppo_crosses(0.9)
    assert v.not_judged("smoke").label == "n/a (smoke)" and v.not_judged("smoke").criterion == v.criterion
    with pytest.raises(ValueError):
        V.Verdict(V.INCONCLUSIVE, "criterion")  # an inconclusive verdict must say why
    with pytest.raises(ValueError):
        V.Verdict("maybe", "criterion")
