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

`--resample OUT` (one RUN) also writes the union as the actor fits it: `--rows` rows drawn
with replacement in proportion to their shares of the fit (seeded), each a one-step
episode with its true reward (where the data and the demos have them), so that BC on all
of OUT (`otpipe train OUT --algo bc10 --param top_fraction=1`) is a fixed-weight stand-in
for DemoDICE's actor; `--without-demos` draws none of the demos' rows nor their copies in
the data, to see what the fit's lean towards them costs.

Not part of `make bench` (one measurement of one run, no speed ratio).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from otpipe.agents import demodice, weighting
from otpipe.agents.bc import true_reward_column
from otpipe.agents.configs import DemoDICEConfig
from otpipe.agents.train import RUN_FILE, load_trained
from otpipe.data.schema import DatasetMeta, make_table, read_dataset, write_dataset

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
    copies = copies_of(data)
    return data_adv, demo_adv, copies, learner.config, {"data": data_logit, "demos": demo_logit}


def copies_of(data: dict) -> np.ndarray:
    """Whether each dataset row's (s, a) is one of the demos' (top-K demos are the data's own episodes)."""
    pair = lambda p: np.ascontiguousarray(np.concatenate([data[p + "observation"], data[p + "action"]], 1))
    demos = {row.tobytes() for row in pair("expert_")}
    return np.fromiter((row.tobytes() in demos for row in pair("")), bool, len(data["observation"]))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", metavar="RUN")
    parser.add_argument("--top", type=float, default=0.01, help="the heaviest fraction of rows whose share is printed")
    parser.add_argument("--resample", type=Path, metavar="OUT", help="write the union drawn by the fit's shares")
    parser.add_argument("--without-demos", action="store_true", help="draw none of the demos' rows nor their copies")
    parser.add_argument("--rows", type=int, help="rows to draw (default: the union's)")
    parser.add_argument("--seed", type=int, default=0, help="of the draw")
    args = parser.parse_args(argv)
    if args.resample and len(args.runs) != 1:
        parser.error("--resample takes one RUN")
    for run in args.runs:
        fit = report(run, args.top)
    if args.resample:
        out = resample(args.runs[0], fit, args.resample, args.rows, args.without_demos, args.seed)
        print(f"wrote {out.meta.transitions:,} rows drawn by the fit's shares to {out.path}")


def report(run: Path, top: float) -> dict:
    """Print the run's figures; return each union row's share of the fit and which rows are the demos'."""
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
    return {"shares": fit["shares"], "demo_rows": demo_rows}


def resample(run: Path, fit: dict, out: Path, rows: int | None, without_demos: bool, seed: int):
    """The run's union (its dataset's rows, then its demos') drawn by `fit`'s shares into a
    dataset of one-step episodes at `out`, written atomically."""
    record = json.loads((run / RUN_FILE).read_text())
    dataset, experts = (read_dataset(record[k]["path"]) for k in ("dataset", "experts"))
    p = np.where(fit["demo_rows"], 0.0, fit["shares"]) if without_demos else fit["shares"]
    if not p.sum() > 0:
        raise SystemExit(f"{run}: every row of its union is a demo's or a copy of one; nothing to draw without them")
    drawn = np.random.default_rng(seed).choice(p.size, size=rows or p.size, p=p / p.sum())
    columns = ("observation", "action", "next_observation", "terminal")
    union = {k: np.concatenate([dataset.column(k), experts.column(k)]) for k in columns}
    try:  # the true rewards where both have them (BC on all of OUT ranks its one-step episodes by them)
        union["reward"] = np.concatenate([d.column(true_reward_column(d)) for d in (dataset, experts)])
    except ValueError:
        union["reward"] = None
    n = drawn.size
    table = make_table(
        episode_id=np.arange(n),
        step=np.zeros(n),
        timeout=~union["terminal"][drawn],
        **{k: None if v is None else v[drawn] for k, v in union.items()},
    )
    name = f"{dataset.meta.name}-demodice-fit{'-without-demos' if without_demos else ''}"
    meta = DatasetMeta(
        name,
        dataset.meta.env_id,
        dataset.meta.obs_dim,
        dataset.meta.act_dim,
        ref_min_score=dataset.meta.ref_min_score,
        ref_max_score=dataset.meta.ref_max_score,
        source={"demodice_fit_of": str(run), "without_demos": without_demos, "seed": seed},
    )
    return write_dataset(out, table, meta, episodes_per_shard=50_000)


if __name__ == "__main__":
    main()
