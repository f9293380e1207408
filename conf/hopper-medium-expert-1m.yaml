# The pipeline issue's headline comparison: a generated hopper-medium-expert of about
# 1M transitions, its best episode as the one expert demo, IQL on OT labels next to
# IQL on the true rewards, 100k updates, 3 seeds, 10 evaluation episodes each.
#   OTPIPE_HOME=/somewhere/persistent .venv/bin/otpipe run conf/hopper-medium-expert-1m.yaml
# Every step is cached and training resumes from checkpoints, so an interrupted run
# picks up where it stopped when started again with the same OTPIPE_HOME.
name: hopper-medium-expert-1m
dataset:
  make: hopper-medium-expert
  transitions: 1000000
  seed: 0
experts:
  top_k: 1
methods:
  - {labeller: ot, learner: iql}
  - {labeller: "true", learner: iql}
labellers:
  ot: {epsilon: 0.01, alpha: 5.0, beta: 5.0, cost: cosine, atoms: obs}
learners:
  iql: {}
steps: 100000
seeds: [0, 1, 2]
episodes_per_shard: 100
evaluation: {episodes: 10, seed: 0}
