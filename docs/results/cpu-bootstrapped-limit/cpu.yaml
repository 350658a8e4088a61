# The cpu scale (src/hetmarl/paper/scales/cpu.yaml) with the time limit that the reports of this
# folder trained with: bootstrapped from the critic's value (ppo.time_limit=bootstrap). Named
# cpu.yaml, so that its runs and reports are those of a folder named cpu/ (README.md says how to
# extend them).
description: the cpu scale with the time limit bootstrapped (the default before ppo.time_limit=terminal)
preset: fast
judged: true
# One checkpoint (and the best) per run, small enough to commit beside config.yaml and metrics.csv.
set:
  train.keep_checkpoints: 1
  # The cpu reports of this generation trained before this default changed.
  ppo.time_limit: bootstrap
scenarios:
  het_mass: {iterations: 300, seeds: [0]}            # the paper's 300
  give_way_paper: {iterations: 300, seeds: [0]}      # Fig. 4's 300 (9 M frames)
  joint_passage_size: {iterations: 250, seeds: [0]}  # the paper's 800 do not fit two hours
  # Fig. 8 needs a team that completes give_way in ideal simulation. With appendix B's robot-collision
  # penalty from the start, both hetmarl and BenchMARL stop on the 6.2 plateau on most seeds
  # (docs/give_way_plateau.md); without it HetGPPO solved every seed tried. The departure is stated
  # in the report.
  give_way:
    iterations: 100
    seeds: [0]
    set: {env.kwargs.agent_collision_penalty: 0.0}
  # The paper's 1 000 do not fit; Fig. 7's four runs (two models, two noise levels) at 100 fit one
  # sitting on two cores, and a later invocation with a larger count extends them.
  joint_passage: {iterations: 100, seeds: [0]}
training_noise: [0.0, 0.2]
noise_levels: [0.0, 2.0, 9]
episodes: 100
deploy_runs: 10
deploy_seconds: 60.0
