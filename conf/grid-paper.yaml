# The report's grid at the papers' budget, for a GPU or a cluster (`runner: {kind: dask,
# address: ...}` puts one training per worker): {halfcheetah, hopper, walker2d} x
# {medium, medium-expert} at D4RL's sizes (1M and 2M transitions, generated from the
# shipped behaviour policies), 1M updates, 5 seeds, 10 evaluation episodes; Tables 1, 4,
# 6 and 7 of the report; the three medium-replay datasets (OTR's and SEABO's table) and
# antmaze-umaze and antmaze-medium-play at 1M transitions (Tables 2 and 5).
#   .venv/bin/otpipe grid conf/grid-paper.yaml
# Every step is cached and training resumes from its checkpoints: rerun the same
# command (same $OTPIPE_HOME) after an interruption.
name: report-grid-paper
budget: >-
  The papers' budget: D4RL's dataset sizes (medium 1M, medium-expert 2M transitions),
  1M updates per training, 5 seeds, 10 final evaluation episodes per seed.
datasets:
  - {name: halfcheetah-medium, make: halfcheetah-medium}
  - {name: halfcheetah-medium-expert, make: halfcheetah-medium-expert}
  - {name: hopper-medium, make: hopper-medium}
  - {name: hopper-medium-expert, make: hopper-medium-expert}
  - {name: walker2d-medium, make: walker2d-medium}
  - {name: walker2d-medium-expert, make: walker2d-medium-expert}
  - {name: hopper-medium-replay, make: hopper-medium-replay}
  - {name: halfcheetah-medium-replay, make: halfcheetah-medium-replay}
  - {name: walker2d-medium-replay, make: walker2d-medium-replay}
  # AntMaze: IQL on the true reward against IQL+OT with 1 and 10 demos; the family's settings
  # (IQL's, OTR's, 100 evaluation episodes) apply. The report's "antmaze-medium" is read as medium-play.
  - name: antmaze-umaze
    make: antmaze-umaze
    published_as: antmaze-umaze-v0
    overrides: &antmaze
      methods:
        - {labeller: "true", learner: iql}
        - {labeller: ot, learner: iql}
        - {labeller: ot, learner: iql, variant: 10demos, experts: {top_k: 10}}
      evaluation: {seed: 0, every: 50000, episodes_during: 20}
  - {name: antmaze-medium-play, make: antmaze-medium-play, published_as: antmaze-medium-v0, overrides: *antmaze}
pipeline:
  experts: {top_k: 1}
  methods:
    - {labeller: "true", learner: iql}                 # Table 1: IQL (true r)
    - {labeller: oril, learner: iql}                   # Table 1: IQL+ORIL
    - {labeller: none, learner: demodice}              # Table 1: DemoDICE (1 demo)
    - {labeller: ot, learner: iql}                     # Tables 1, 4: IQL+OT, 1 demo
    - {labeller: ot, learner: iql, variant: 10demos, experts: {top_k: 10}}       # Tables 4, 6
    - {labeller: ot, learner: iql, variant: 10demos-a1b1, experts: {top_k: 10},  # Table 6
       labeller_params: {alpha: 1.0, beta: 1.0}}
    - {labeller: "true", learner: td3bc}               # Table 7
    - {labeller: ot, learner: td3bc}                   # Table 7, 1 demo
  labellers:
    # alpha and beta are the family's: 5 and 5 on locomotion (the labeller's defaults), 5 and 1 on AntMaze
    ot: {epsilon: 0.01, cost: cosine, atoms: obs, threshold: 1.0e-4}
    oril: {eta: 0.5, learning_rate: 1.0e-4, hidden: [256, 256], batch_size: 256, steps: 10000}
  steps: 1000000
  seeds: [0, 1, 2, 3, 4]
  episodes_per_shard: 100
  evaluation: {episodes: 10, seed: 0, every: 50000, episodes_during: 5}
# The other labellers and learners, as optional rows: `--set include_optional=true`.
optional_methods:
  - {labeller: uds, learner: iql}
  - {labeller: pwil, learner: iql}
  - {labeller: seabo, learner: iql, learner_params: {reward_scaling: none}}
  - {labeller: none, learner: bc}
  - {labeller: none, learner: bc10}
  - {labeller: none, learner: bc10, variant: all, learner_params: {top_fraction: 1.0}}  # BC on all of the data
  - {labeller: oril, learner: iql, variant: nnpu, labeller_params: {non_negative: true}}  # docs/methods.md#oril
  - {labeller: ot, learner: td3bc, variant: centred, learner_params: {centre_rewards: true}}  # docs/methods.md#td3bc
tables: [report-table1, report-table4, report-table6, report-table7, report-table2, report-table5, otr-seabo-locomotion]
runner: {kind: local}
