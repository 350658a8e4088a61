# hetmarl reproduce NAME --scale smoke: seconds per figure. It checks the pipeline (the tests use
# it); its numbers mean nothing and its claims read "n/a (smoke)".
description: two iterations of two 50-step episodes, whatever the scenario
preset: fast
judged: false
# Config keys applied to every training of this scale (dotted, as for `hetmarl train --set`).
set:
  env.max_steps: 50
  ppo.batch_size: 100
  ppo.minibatch_size: 50
  ppo.epochs: 1
  train.iterations: 2
# Per scenario: seeds (default [0]), iterations (default: the preset's budget for the
# scenario; for the fast preset that is the scenario's `fast` budget, `hetmarl scenarios`) and
# extra config keys.
scenarios: {}
training_noise: [0.0, 0.2]        # Fig. 7: training observation-noise levels
noise_levels: [0.0, 2.0, 3]       # Fig. 5: START, STOP, COUNT of deployment-noise levels
episodes: 4                       # evaluation episodes per run (Fig. 3 returns, Fig. 5 per level)
deploy_runs: 2                    # Fig. 8: separate resets per model and condition
deploy_seconds: 3.0               # Fig. 8: seconds each deployment runs
