# The baselines issue's comparison table: a generated hopper-medium-expert of about
# 200k transitions, its best episode as the one expert demo; every labeller with IQL,
# true and OT rewards with TD3+BC, BC on the demo, 10% BC (the best tenth of episodes by
# true return) and DemoDICE; 50k updates, 2 seeds.
#   OTPIPE_HOME=/somewhere/persistent .venv/bin/otpipe run conf/hopper-medium-expert-200k.yaml
# Every step is cached and training resumes, so an interrupted run continues when
# started again with the same OTPIPE_HOME.
name: hopper-medium-expert-200k
dataset:
  make: hopper-medium-expert
  transitions: 200000
  seed: 0
experts:
  top_k: 1
methods:
  - {labeller: ot, learner: iql}
  - {labeller: "true", learner: iql}
  - {labeller: uds, learner: iql}
  - {labeller: oril, learner: iql}
  - {labeller: pwil, learner: iql}
  # SEABO trains IQL on its rewards unscaled; its published defaults, then its published
  # setting for hopper-medium-expert.
  - {labeller: seabo, learner: iql, learner_params: {reward_scaling: none}}
  - {labeller: seabo, learner: iql, variant: hme, labeller_params: {alpha: 10.0, beta: 0.1}, learner_params: {reward_scaling: none}}
  - {labeller: ot, learner: td3bc}
  - {labeller: "true", learner: td3bc}
  - {labeller: none, learner: bc}
  - {labeller: none, learner: bc10}
  - {labeller: none, learner: demodice}
labellers:
  ot: {epsilon: 0.01, alpha: 5.0, beta: 5.0, cost: cosine, atoms: obs, threshold: 1.0e-4}
  uds: {}
  oril: {eta: 0.5, learning_rate: 1.0e-4, hidden: [256, 256], batch_size: 256, steps: 10000}
  pwil: {alpha: 5.0, beta: 5.0, atoms: obs+action}
  seabo: {alpha: 1.0, beta: 0.5}
learners:
  iql: {}
  td3bc: {}
  bc: {}
  demodice: {}
steps: 50000
seeds: [0, 1]
episodes_per_shard: 50
evaluation: {episodes: 10, seed: 0}
