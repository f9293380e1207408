"""How IQL's advantage weights spread over a trained run's data, at several temperatures.

`python -m benchmarks.iql_weights RUN [--temperatures 0 1 3 10] [--rows 20000]`

RUN is an `otpipe train` run folder (its `run.json` and `checkpoints/`; a grid's
`seedN` folder is one). The run's critic and value function at its last checkpoint give
each of `--rows` rows of its dataset an advantage `min Q(s, a) - V(s)`; at each temperature
the benchmark prints the effective sample size of the actor's weights `exp(T * adv)`
(clipped at the run's `max_weight`) as a fraction of the rows, the fraction at the clip,
and the share the heaviest 5 % of rows carry (`otpipe.agents.iql.weight_spread`): how much
of a batch the advantage-weighted fit of the actor learns from. Then the advantage's
quantiles.

Not part of `make bench` (one measurement of one run, no speed ratio).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from otpipe.agents import iql
from otpipe.agents.train import load_trained


def run_advantages(run: Path, rows: int, seed: int = 0) -> tuple[np.ndarray, float]:
    """The advantages of `rows` random rows of the run's dataset, and its max weight."""
    try:
        learner, data, state = load_trained(run, "iql", "IQL's: it has no advantage weights")
    except ValueError as error:
        raise SystemExit(str(error)) from None
    n = len(data["observation"])
    picked = np.random.default_rng(seed).choice(n, min(rows, n), replace=False)
    batch = {key: jnp.asarray(value[picked]) for key, value in data.items()}
    return np.asarray(iql.advantages(state, batch, learner.config)), learner.config.max_weight


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--temperatures", type=float, nargs="+", default=[0.0, 1.0, 3.0, 10.0])
    parser.add_argument("--rows", type=int, default=20_000)
    args = parser.parse_args(argv)
    adv, max_weight = run_advantages(args.run, args.rows)
    print(f"{args.run}: advantage weights over {adv.size:,} rows (clip {max_weight:g})")
    for temperature in args.temperatures:
        spread = iql.weight_spread(adv, temperature, max_weight)
        print(
            f"  temperature {temperature:g}: effective sample {spread['effective_fraction']:.3f} of the rows, "
            f"{spread['clipped_fraction']:.3f} at the clip, the heaviest 5 % carry {spread['top_share']:.2f}"
        )
    quantiles = ", ".join(f"{q:.3f}" for q in np.quantile(adv, [0.05, 0.25, 0.5, 0.75, 0.95]))
    print(f"  advantage quantiles 5/25/50/75/95 %: {quantiles}")


if __name__ == "__main__":
    main()
