"""Where a trained DemoDICE run's actor weights fall over its union of demos and data.

`python -m benchmarks.demodice_weights RUN... [--top 0.01]`

Each RUN is an `otpipe train --algo demodice` run folder (its `run.json` and `checkpoints/`;
a grid's `seedN` folder is one). The run's discriminator and nu at its last checkpoint
give every row of the union (the dataset's rows and the expert demos') an advantage
`A = D(s, a) + discount * nu(s') - nu(s)` (`otpipe.agents.demodice.advantages`), and the
actor's weights are `exp(A / (1 + alpha))`. The benchmark prints their effective sample
size as a fraction of the union and the share the heaviest `--top` of rows carry
(`otpipe.agents.weighting.spread`), the share the demos' own rows carry against their
share of the rows (a DemoDICE that puts most of it there is cloning the demos), and the
discriminator's mean logits on both.

Not part of `make bench` (one measurement of one run, no speed ratio).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from otpipe.agents import demodice, weighting
from otpipe.agents.train import load_trained

CHUNK = 50_000  # rows a forward pass, to bound memory on a 1M-row union


def union_advantages(run: Path) -> tuple[np.ndarray, np.ndarray, float, dict]:
    """A on the dataset's rows and on the demos' rows, the run's alpha, and mean logits."""
    try:
        learner, data, state = load_trained(run, "demodice", "DemoDICE's")
    except ValueError as error:
        raise SystemExit(str(error)) from None

    def advantages(prefix: str) -> tuple[np.ndarray, float]:
        rows = [data[prefix + k] for k in demodice.SAMPLED]  # observation, action, next_observation
        adv, logit = [], []
        for i in range(0, len(rows[0]), CHUNK):
            obs, act, nxt = (jnp.asarray(x[i : i + CHUNK]) for x in rows)
            adv.append(np.asarray(demodice.advantages(state, obs, act, nxt, learner.config)))
            logit.append(np.asarray(demodice.discriminator_logits(state, obs, act, learner.config)))
        return np.concatenate(adv), float(np.concatenate(logit).mean())

    (data_adv, data_logit), (demo_adv, demo_logit) = advantages(""), advantages("expert_")
    return data_adv, demo_adv, learner.config.alpha, {"data": data_logit, "demos": demo_logit}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", metavar="RUN")
    parser.add_argument("--top", type=float, default=0.01, help="the heaviest fraction of rows whose share is printed")
    args = parser.parse_args(argv)
    for run in args.runs:
        report(run, args.top)


def report(run: Path, top: float) -> None:
    data_adv, demo_adv, alpha, logits = union_advantages(run)
    adv = np.concatenate([data_adv, demo_adv]) / (1.0 + alpha)
    w = np.exp(adv - adv.max())
    n, n_demo = w.size, demo_adv.size
    spread = weighting.spread(w, top)
    demo_share = float(w[-n_demo:].sum() / w.sum())
    print(f"{run}: DemoDICE weights over the union's {n:,} rows ({n_demo:,} of them the demos', {n_demo / n:.2%})")
    print(
        f"  effective sample {spread['effective_fraction']:.4f} of the union, "
        f"the heaviest {top:.0%} of rows carry {spread['top_share']:.2%}"
    )
    print(f"  the demos' rows carry {demo_share:.2%} of the weight, {demo_share / (n_demo / n):.1f} times their share")
    print(f"  discriminator logits (means): demos {logits['demos']:.2f}, data {logits['data']:.2f}")


if __name__ == "__main__":
    main()
