"""Where a trained DemoDICE run's actor weights fall over its union of demos and data.

`python -m benchmarks.demodice_weights RUN... [--top 0.01]`

Each RUN is an `otpipe train --algo demodice` run folder (its `run.json` and `checkpoints/`;
a grid's `seedN` folder is one). The run's discriminator and nu at its last checkpoint
give every row of the union (the dataset's rows and the expert demos') an advantage
`A = D(s, a) + discount * nu(s') - nu(s)` (`otpipe.agents.demodice.advantages`), and the
actor's weights are `exp(A / (1 + alpha))`, divided by their batch's mean. So the
benchmark prints what the actor fits, over batches of the run's size
(`otpipe.agents.weighting.batch_normalised`): a batch's median effective sample, and
every row's share of the fit, with its effective sample over the union and the share the
heaviest `--top` of rows carry; the share the demos' transitions carry (with their copies
in the data, where the demos were picked from it) against their share of the rows (a
DemoDICE that puts most of it there is cloning the demos); the same figures for one
weight over the whole union, without the batches (a handful of outlying rows can carry
most of that and still only their own few batches); and the discriminator's mean logits.

Not part of `make bench` (one measurement of one run, no speed ratio).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from otpipe.agents import demodice, weighting
from otpipe.agents.configs import DemoDICEConfig
from otpipe.agents.train import load_trained

CHUNK = 50_000  # rows a forward pass, to bound memory on a 1M-row union


def union_advantages(run: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, DemoDICEConfig, dict]:
    """A on the dataset's rows and on the demos' rows, which of the dataset's rows copy a
    demo's, the run's config and the mean logits."""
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
    copies = copies_of(data, "expert_")
    return data_adv, demo_adv, copies, learner.config, {"data": data_logit, "demos": demo_logit}


def copies_of(data: dict, prefix: str) -> np.ndarray:
    """Whether each dataset row's (s, a) is one of the demos' (top-K demos are the data's own episodes)."""
    pair = lambda p: np.ascontiguousarray(np.concatenate([data[p + "observation"], data[p + "action"]], 1))
    demos = {row.tobytes() for row in pair(prefix)}
    return np.fromiter((row.tobytes() in demos for row in pair("")), bool, len(data["observation"]))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", metavar="RUN")
    parser.add_argument("--top", type=float, default=0.01, help="the heaviest fraction of rows whose share is printed")
    args = parser.parse_args(argv)
    for run in args.runs:
        report(run, args.top)


def report(run: Path, top: float) -> None:
    data_adv, demo_adv, copies, config, logits = union_advantages(run)
    adv = np.concatenate([data_adv, demo_adv]) / (1.0 + config.alpha)
    w = np.exp(adv - adv.max())
    n, n_demo = w.size, demo_adv.size
    demo_rows = np.r_[copies, np.ones(n_demo, bool)]
    fit = weighting.batch_normalised(w, config.batch_size)
    print(
        f"{run}: DemoDICE weights over the union's {n:,} rows ({n_demo:,} of them the demos', {n_demo / n:.2%}; "
        f"{copies.sum():,} of the data's copy them)"
    )
    for how, shares in (("as the actor fits them, per batch", fit["shares"]), ("one weight over the union", w)):
        spread = weighting.spread(shares, top)
        demo_share = shares[-n_demo:].sum() / shares.sum()
        with_copies = shares[demo_rows].sum() / shares.sum()
        print(
            f"  {how}: effective sample {spread['effective_fraction']:.4f} of the union, the heaviest {top:.0%} "
            f"of rows carry {spread['top_share']:.2%}; the demos' rows {demo_share:.2%} "
            f"({demo_share / (n_demo / n):.1f} times their share), with their copies {with_copies:.2%}"
        )
    print(f"  a batch of {config.batch_size}: median effective sample {fit['batch_effective_fraction']:.3f} of it")
    print(f"  discriminator logits (means): demos {logits['demos']:.2f}, data {logits['data']:.2f}")


if __name__ == "__main__":
    main()
