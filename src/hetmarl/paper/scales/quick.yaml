# hetmarl reproduce NAME --scale quick: what fits a 2-core laptop (minutes to about an hour per
# figure). Copy this file, change it and pass the copy: `--scale my_scale.yaml`.
description: fits a 2-core laptop
preset: fast
judged: true
set: {}
# Iterations come from each scenario's `fast` budget (the scenario registry, `hetmarl
# scenarios`), the one place that owns them.
scenarios:
  het_mass: {seeds: [0]}
  give_way: {seeds: [0]}           # only Fig. 8 trains it; it deploys one model of each kind
  give_way_paper: {seeds: [0]}
  joint_passage_size: {seeds: [0]}
  joint_passage: {seeds: [0]}
training_noise: [0.0, 0.2]
noise_levels: [0.0, 2.0, 9]
episodes: 50
deploy_runs: 10
deploy_seconds: 60.0
