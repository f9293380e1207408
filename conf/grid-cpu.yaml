# The report's grid at a CPU budget for this 2-core machine: the datasets of the report,
# the medium-replay rows of OTR's and SEABO's table, AntMaze's Tables 2 and 5, the methods
# of Tables 1, 4, 6 and 7, 2 seeds.
#   .venv/bin/otpipe grid conf/grid-cpu.yaml
# Every step is cached and training resumes from its checkpoints: after an
# interruption, the same command (same $OTPIPE_HOME) continues where it stopped; a few
# datasets at a time: --set 'only=[hopper-medium]' (and some of a row's methods: --set
# 'only_methods=[demodice+none]'), then `otpipe grid-report` merges the parts.
name: report-grid-cpu
budget: >-
  CPU budget (2 cores): generated datasets of 100k transitions (medium), 200k
  (medium-expert: 100k medium then 100k expert), the SAC runs' whole buffers up to their
  medium policies (medium-replay, 125k-225k) and 1M (AntMaze, D4RL's size); 100k updates
  per training on medium and medium-replay, 200k on medium-expert and AntMaze (the
  papers: 1M), chosen so that IQL on the true rewards reaches the dataset's own score
  (measured on hopper-medium-expert: 64.8 at 60k updates, 98 from 120k; behaviour 64.1);
  every training evaluated during training for its score curve (locomotion 5 episodes
  every 10k updates, AntMaze 20 every 25k); 2 seeds (the papers: 5); 10 final evaluation
  episodes per seed (AntMaze 100). Updates were spent before cells: no optional rows,
  the fewest seeds the grid allows. About 25 hours of this machine in all (estimated from
  the training rates in docs/benchmarks.md: 1.9 h a dataset at 100k updates, 3.8 h at
  200k, DemoDICE, at a quarter of IQL's rate, two fifths of it), four times the six hours
  aimed at: the grid runs in parts, a few datasets a sitting.
datasets:
  # medium first: the trainings run in this order, so an interrupted grid has whole rows
  - {name: halfcheetah-medium, make: halfcheetah-medium, transitions: 100000}
  - {name: hopper-medium, make: hopper-medium, transitions: 100000}
  - {name: walker2d-medium, make: walker2d-medium, transitions: 100000}
  - {name: halfcheetah-medium-expert, make: halfcheetah-medium-expert, transitions: 200000, overrides: {steps: 200000}}
  - {name: hopper-medium-expert, make: hopper-medium-expert, transitions: 200000, overrides: {steps: 200000}}
  - {name: walker2d-medium-expert, make: walker2d-medium-expert, transitions: 200000, overrides: {steps: 200000}}
  # medium-replay: otpipe's own SAC runs' buffers up to their medium policies, whole
  # (200k, 125k, 225k transitions: docs/methods.md#medium-replay), rows of the OTR/SEABO table
  - {name: hopper-medium-replay, make: hopper-medium-replay}
  - {name: halfcheetah-medium-replay, make: halfcheetah-medium-replay}
  - {name: walker2d-medium-replay, make: walker2d-medium-replay}
  # AntMaze (the report's Tables 2 and 5): IQL on the true sparse reward against IQL+OT with
  # 1 and 10 demos; the AntMaze settings (IQL's, OTR's, 100 final evaluation episodes) come
  # from the dataset's family. The report's "antmaze-medium" is read as medium-play.
  - name: antmaze-umaze
    make: antmaze-umaze
    transitions: 1000000
    published_as: antmaze-umaze-v0
    overrides: &antmaze
      # 1M transitions are ~51k episodes (every step at the goal ends one): 50 a shard made
      # 1,020 shards, and Prefect's cost per task (~0.1 s) the labelling's slowest part
      episodes_per_shard: 1000
      methods:
        - {labeller: "true", learner: iql}
        - {labeller: ot, learner: iql}
        - {labeller: ot, learner: iql, variant: 10demos, experts: {top_k: 10}}
        # Not the papers': IQL at temperature 1. At their 10 the actor's weights leave a
        # ninth of each batch on this generated data and its policies stall; at 1 they learn
        # (docs/benchmarks.md#antmaze-what-iqls-actor-learns-from)
        - {labeller: "true", learner: iql, variant: t1, learner_params: {temperature: 1.0}}
        - {labeller: ot, learner: iql, variant: t1, learner_params: {temperature: 1.0}}
        - {labeller: ot, learner: iql, variant: 10demos-t1, experts: {top_k: 10}, learner_params: {temperature: 1.0}}
      steps: 200000
      evaluation: {seed: 0, every: 25000, episodes_during: 20}
  - {name: antmaze-medium-play, make: antmaze-medium-play, transitions: 1000000, published_as: antmaze-medium-v0,
     overrides: *antmaze}
pipeline:
  experts: {top_k: 1}
  methods:
    - {labeller: "true", learner: iql}                 # Table 1: IQL (true r)
    - {labeller: ot, learner: iql}                     # Tables 1, 4: IQL+OT, 1 demo
    - {labeller: oril, learner: iql}                   # Table 1: IQL+ORIL
    - {labeller: none, learner: demodice}              # Table 1: DemoDICE (1 demo)
    - {labeller: ot, learner: iql, variant: 10demos, experts: {top_k: 10}}       # Tables 4, 6
    - {labeller: ot, learner: iql, variant: 10demos-a1b1, experts: {top_k: 10},  # Table 6
       labeller_params: {alpha: 1.0, beta: 1.0}}
    - {labeller: "true", learner: td3bc}               # Table 7
    - {labeller: ot, learner: td3bc}                   # Table 7, 1 demo
  labellers:
    # alpha and beta are the family's: 5 and 5 on locomotion (the labeller's defaults), 5 and 1 on AntMaze
    ot: {epsilon: 0.01, cost: cosine, atoms: obs, threshold: 1.0e-4}
    oril: {eta: 0.5, learning_rate: 1.0e-4, hidden: [256, 256], batch_size: 256, steps: 10000}
  steps: 100000
  seeds: [0, 1]
  episodes_per_shard: 50
  evaluation: {episodes: 10, seed: 0, every: 10000, episodes_during: 5}
optional_methods:
  - {labeller: uds, learner: iql}
  - {labeller: pwil, learner: iql}
  - {labeller: seabo, learner: iql, learner_params: {reward_scaling: none}}
  - {labeller: none, learner: bc}
  - {labeller: none, learner: bc10}
  # BC on all of the data (10% BC's learner keeping every episode): what the weighted BC of
  # DemoDICE and IQL's actor reweights
  - {labeller: none, learner: bc10, variant: all, learner_params: {top_fraction: 1.0}}
  # ORIL with the nnPU loss (clamped at 0): the published loss diverged on walker2d-medium-replay
  # (docs/methods.md#oril)
  - {labeller: oril, learner: iql, variant: nnpu, labeller_params: {non_negative: true}}
  # TD3+BC on OT labels less their mean: labels that are mostly a constant (halfcheetah-
  # medium-replay's) shrink its lambda until the actor clones the data (docs/methods.md#td3bc)
  - {labeller: ot, learner: td3bc, variant: centred, learner_params: {centre_rewards: true}}
tables: [report-table1, report-table4, report-table6, report-table7, report-table2, report-table5, otr-seabo-locomotion]
# One training at a time: a stack of seeds already spreads over both cores (cores are JAX
# devices); two IQL stacks at once made about 230 seed-updates/s in all (the grid's
# first hour), one alone about 320 (docs/benchmarks.md).
runner: {kind: local, workers: 1}
