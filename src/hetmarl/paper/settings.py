"""The paper's facts behind ``hetmarl reproduce``: which scenario each figure trains on, the
iterations the paper states, and how each scenario and figure departs from the paper.

Pure data, in one place, so that a figure's scenario changes in one line: ``FIGURE_SCENARIOS``
maps each figure to the scenario(s) it trains on; ``SCENARIO_NOTES`` and ``FIGURE_NOTES`` are the
departures from the paper each report states (facts from the authors' scripts: the project notes
on the paper's settings). How long each scale trains is in ``scales/*.yaml`` (``paper.scales``).
"""

from __future__ import annotations

# --------------------------------------------------------------------------- scenario per figure
SCENARIO_A = "het_mass"
SCENARIO_B = "give_way_paper"
"""Scenario B as trained for Fig. 4 and swept for Fig. 5b: the paper-era give_way dynamics, as the
paper trained Fig. 4 ("give_way" here would use VMAS 1.5.2's robot-tuned one instead)."""
SCENARIO_B_DEPLOYED = "give_way"
"""Fig. 8 deploys VMAS 1.5.2's robot-tuned give_way, the line that was deployed on the robots."""
PASSAGE_SIZE = "joint_passage_size"
PASSAGE_PACKAGE = "joint_passage"

SCALE_NAMES = ("smoke", "quick", "cpu", "paper")
"""The built-in scales, one ``scales/NAME.yaml`` each."""

FIGURE_SCENARIOS: dict[str, tuple[str, ...]] = {
    "fig3-vector-field": (SCENARIO_A,),
    "fig4-give-way": (SCENARIO_B,),
    "fig5-noise": (SCENARIO_A, SCENARIO_B),
    "fig6-passage-size": (PASSAGE_SIZE,),
    "fig7-training-noise": (PASSAGE_PACKAGE,),
    "fig8-deployment": (SCENARIO_B_DEPLOYED,),
}

# --------------------------------------------------------------------------- the paper's iterations
PAPER_ITERATIONS = {
    # Iteration counts the paper states (its own iterations; hetmarl.analysis.budget has their frames).
    "give_way_hetgppo_solved": 20,
    "give_way_gppo_solved": 300,
}
PAPER_TRAINED = {"give_way": 300, "give_way_paper": 300, "joint_passage": 1000}
"""Iterations the paper trained per scenario, where it says (Fig. 4's script, Fig. 7's caption)."""

# --------------------------------------------------------------------------- departures from the paper
SCENARIO_NOTES = {
    "het_mass": (
        "VMAS's `het_mass` (masses 4±1 and 2±1, drawn once per reset for the whole batch) instead of the authors' "
        "`het_test` (second mass 5, force range 15, energy ×3), which VMAS does not ship; the vector-field method "
        "(other observation features zeroed, both velocities swept) is the authors'."
    ),
    "give_way": (
        "VMAS 1.5.2's robot-tuned `give_way` (0.5 m/s, dt 0.05, a PID velocity controller with a 0.08 dead zone, "
        "500-step episodes, no termination, observations `[pos, vel]`), not the paper-era give_way of Fig. 4 "
        "(×100 shaping, a 200 bonus, termination with both robots on goal, 200 steps, dt 0.1, observations "
        "`[pos, vel, pos]`, which hetmarl's position copy in the node features restores): a crossing takes about "
        "175 steps instead of 45. hetmarl's defaults add the authors' later script's training noise 0.05 and final "
        "reward 0.005, and appendix B's −0.1 for collisions between the robots."
    ),
    "give_way_paper": (
        "`give_way_paper`, hetmarl's rebuild of the paper-era give_way that Fig. 4 was trained on (×100 shaping, "
        "a 200 bonus, termination with both robots on goal, 200-step episodes, dt 0.1) on top of VMAS 1.5.2's map; "
        "Fig. 8 deploys 1.5.2's robot-tuned `give_way` instead, the line that went to the robots."
    ),
    "joint_passage_size": (
        "The paper's scenario was the `aamas`-era `joint_size.py`: velocity-controlled robots with u_range 0.5, "
        "collision reward −0.1 and every agent penalised for touching a wall, where VMAS 1.5.2 defaults to force "
        "actions with u_range 1, no collision reward and only the last agent penalised; the kwargs above are what "
        "these runs used. The rod is not collidable, so `passed` alone does not show which gap each robot used."
    ),
    "joint_passage": (
        "VMAS 1.5.2's `joint_passage` (asymmetric package); the runs use the fixed passage of the authors' script "
        "(`fixed_passage`), while the paper's text says the gap is placed randomly."
    ),
}
FIGURE_NOTES = {
    "fig5-noise": (
        "Normalisation: one fixed map for both models, 0 = a uniform-random team and 1 = the scenario's scripted "
        "team, both noise-free on the same episodes (the authors used one fixed affine map too); a scenario "
        "without a script falls back to 1 = the best noise-free run compared, which the CSV's `reference` "
        "column and the figure say."
    ),
    "fig7-training-noise": ("Training-noise levels: the paper trained 7 levels and states only 0.2; this scale trains {levels}."),
    "fig8-deployment": (
        "Real-like conditions (a 2-step control delay and U(−0.15, 0.15) velocity-estimate noise) are "
        "hetmarl's stand-in for a real robot, not the paper's RoboMaster S1 robots. Completion is the authors' "
        "measure (x only, thresholds at ±2); each run is its own seeded reset."
    ),
}
