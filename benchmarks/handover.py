"""Where a policy's episodes go wrong: from the reset state, or later.

`python -m benchmarks.handover RUN --starter STARTER [--steps 0 10 20 40 100] [--episodes 5]`

RUN and STARTER are `otpipe train` run folders (a grid's `seedN` folder is one) of the same
env. For each N in `--steps`, STARTER's policy acts the first N steps of every episode and
RUN's the rest (both by their mean actions, the evaluation's seeds:
`otpipe.evaluation.rollout_returns`); the benchmark prints the episodes' normalized score
and lengths. A RUN that falls at once from the reset (N = 0) but scores as STARTER does
once STARTER has driven a few steps can walk and cannot start: on walker2d-medium-expert
that is what IQL+OT's fallen seeds do (docs/results/grid-cpu.md, walker2d-medium-expert).

Not part of `make bench` (one measurement of two runs, no speed ratio).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from otpipe.agents.train import load_policy
from otpipe.evaluation import evaluate


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--starter", type=Path, required=True, help="the run whose policy acts the first steps")
    parser.add_argument("--steps", type=int, nargs="+", default=[0, 10, 20, 40, 100])
    parser.add_argument("--episodes", type=int, default=5)
    args = parser.parse_args(argv)
    policy, starter = load_policy(args.run), load_policy(args.starter)
    env_id = policy.metadata["env_id"]
    if starter.metadata["env_id"] != env_id:
        raise SystemExit(f"{args.starter}: a policy for {starter.metadata['env_id']}, not for {env_id} as {args.run}")
    print(f"{args.run} after {args.starter}'s first N steps, {args.episodes} episodes each ({env_id}):")
    for steps in args.steps:
        result = evaluate(env_id, policy.mean_action, args.episodes, starter=starter.mean_action, start_steps=steps)
        lengths = ", ".join(str(n) for n in result.lengths)
        print(f"  N = {steps}: normalized score {result.normalized_score:.1f}, episode lengths {lengths}")


if __name__ == "__main__":
    main()
