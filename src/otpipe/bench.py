"""Benchmarks printed by `make bench` (`otpipe bench ...`): ratios measured in one run.

`iql`: the IQL update rate of the fused loop against one jit call per update, and
both as a fraction of this machine's measured float32 matmul FLOP rate (the FLOPs
of one update come from XLA's own cost analysis of the compiled update).
"""

from __future__ import annotations

import os
import time

import jax
import jax.numpy as jnp
import numpy as np


def matmul_flop_rate(n: int = 1024, seconds: float = 2.0) -> float:
    """Sustained float32 FLOP/s of an n x n matmul, the ceiling for dense MLP work."""
    x = jnp.asarray(np.random.default_rng(0).standard_normal((n, n)), jnp.float32)
    f = jax.jit(lambda a: a @ a)
    f(x).block_until_ready()
    reps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        f(x).block_until_ready()
        reps += 1
    return 2.0 * n**3 * reps / (time.perf_counter() - t0)


def synthetic_data(rows: int, obs_dim: int, act_dim: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "observation": rng.standard_normal((rows, obs_dim)).astype(np.float32),
        "action": rng.uniform(-0.99, 0.99, (rows, act_dim)).astype(np.float32),
        "reward": rng.standard_normal(rows).astype(np.float32),
        "mask": np.ones(rows, np.float32),
        "next_observation": rng.standard_normal((rows, obs_dim)).astype(np.float32),
    }


def update_flops(learner, data) -> float:
    from otpipe.agents import loop

    carry, device, _ = loop._start(learner, data, 0)
    compiled = loop._single.lower(carry, device, learner=learner).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return float(cost.get("flops", float("nan")))


def iql_bench(updates: int = 500, repeats: int = 3, obs_dim: int = 11, act_dim: int = 3) -> dict:
    from otpipe.agents.iql import IQL, IQLConfig
    from otpipe.agents.loop import default_fused, measure_rates

    learner = IQL(IQLConfig())
    data = synthetic_data(100_000, obs_dim, act_dim)
    rates = measure_rates(learner, data, updates=updates, repeats=repeats)
    flops = update_flops(learner, data)
    peak = matmul_flop_rate()
    return {
        "bench": "iql_update",
        "backend": jax.default_backend(),
        "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "obs_dim": obs_dim,
        "act_dim": act_dim,
        "batch_size": IQLConfig().batch_size,
        "updates_per_call": updates,
        **rates,
        "flops_per_update": flops,
        "matmul_flop_rate": peak,
        "fused_fraction_of_matmul_peak": rates["fused_updates_per_s"] * flops / peak,
        "per_update_fraction_of_matmul_peak": rates["per_update_updates_per_s"] * flops / peak,
        "default_fused": default_fused(),
    }
