# hetmarl reproduce NAME --scale paper: the paper's batch sizes, seeds and iteration counts
# (days on a laptop; meant for a GPU machine or a Ray cluster, `--ray`).
description: the paper's batches, seeds and iterations
preset: paper
judged: true
set: {}
scenarios:
  het_mass: {iterations: 300, seeds: [0]}
  give_way: {iterations: 400, seeds: [0]}
  give_way_paper:
    iterations: 300                 # the authors' Fig. 4 script stopped at 300 iterations
    seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]   # Fig. 4: 10 runs
    # The Fig. 4 script's batch: 30 000 frames, 2 048-frame minibatches, 25 passes (appendix A
    # gives 60 000 / 4 096 / 40, the passages' scripts).
    set: {ppo.batch_size: 30000, ppo.minibatch_size: 2048, ppo.epochs: 25}
  joint_passage_size: {iterations: 800, seeds: [0, 1, 2, 3]}
  joint_passage: {iterations: 1000, seeds: [0, 1, 2, 3, 4]}
training_noise: [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3]
noise_levels: [0.0, 2.0, 50]
episodes: 100
deploy_runs: 10
deploy_seconds: 60.0
