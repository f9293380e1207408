"""The offline training loop that every offline learner shares.

The dataset goes on the device once and batches are drawn inside jit
(`jax.random.randint` row indices), so no data crosses from the host per update.
Updates run in chunks of `log_every`; each chunk returns the mean of every metric
over its updates (one history record, ready to be logged as a batch).  A chunk runs
either fused, as one jit call over a `lax.fori_loop` of its updates, or as one jit
call per update with the metrics summed on the device; both run the same updates
(see `default_fused` for which is faster where).  `per_update_baseline` runs the
updates one call each and returns every update's metrics, for tests and benchmarks.

A learner plugs in by subclassing `Learner` (a frozen dataclass, so that it is
hashable and can be a static jit argument) and writing its pure pieces:
`prepare_data`, `init`, `update`, `actor_params`.  The loop owns only the batch key
stream; any randomness an update needs (dropout, target noise) lives in the
learner's own state.  Three class flags say what data a learner reads, so that the
callers (`otpipe.agents.train`, the flows) hand it the right datasets:
`needs_labels` (trains on a reward-labelled dataset), `needs_experts` (also reads
the expert demos) and `trains_on_experts` (its dataset *is* the expert demos).

Checkpoints hold the learner state and the loop's key (safetensors, no pickle) plus,
in their metadata, the step, the history so far and a fingerprint of the run (learner,
config, seed, data shapes and whatever the caller adds).  A run started again with
the same fingerprint continues from its latest checkpoint and ends bit-for-bit where
an uninterrupted run would have.
"""

from __future__ import annotations

import abc
import dataclasses
import json
import os
import re
import time
from collections.abc import Callable, Mapping
from functools import partial
from pathlib import Path
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from otpipe import checkpoint
from otpipe.agents.policy import NumpyPolicy

Batch = dict[str, jnp.ndarray]
History = list[dict[str, float]]


class Learner(abc.ABC):
    """An offline learner as the loop sees it.

    Subclasses are `@dataclasses.dataclass(frozen=True)` records with one field,
    `config` (a frozen, hashable dataclass with at least `batch_size`).
    """

    name: ClassVar[str]
    config_class: ClassVar[type]  # the config dataclass, for building one from overrides
    policy_kind: ClassVar[str]  # a key of `otpipe.agents.policy.POLICY_KINDS`
    needs_labels: ClassVar[bool] = True  # trains on rewards (IQL, TD3+BC), not on demos alone
    needs_experts: ClassVar[bool] = False  # `prepare_data` also takes the expert demos (DemoDICE)
    trains_on_experts: ClassVar[bool] = False  # the dataset to train on is the expert demos (BC)
    config: Any

    @abc.abstractmethod
    def prepare_data(self, dataset, experts=None) -> dict[str, np.ndarray]:
        """A `Dataset` as the row arrays `update` trains on (rewards scaled, masks, ...).

        `experts` (a `Dataset` of expert demos) is given exactly to learners with
        `needs_experts`.
        """

    @abc.abstractmethod
    def init(self, key: jax.Array, obs_dim: int, act_dim: int, data: Mapping[str, np.ndarray]) -> Any:
        """A fresh train-state pytree; `data` is there for learners that need its statistics."""

    @abc.abstractmethod
    def update(self, state: Any, batch: Batch) -> tuple[Any, dict[str, jnp.ndarray]]:
        """One gradient step: pure, traceable, returns scalar metrics."""

    @abc.abstractmethod
    def actor_params(self, state: Any) -> dict:
        """The parameters of the policy network, as `policy.safetensors` stores them."""

    def obs_normalisation(self, data: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
        """(mean, std) the policy applies to observations, for learners that normalise them.

        Learners whose config has `normalise_obs` set standardise by the mean and the
        std + `obs_std_eps` of `data["observation"]`; the others (IQL) do not.
        """
        if not getattr(self.config, "normalise_obs", False):
            return None
        return observation_stats(data["observation"], self.config.obs_std_eps)

    def sample(self, key: jax.Array, data: Batch) -> Batch:
        """A batch drawn uniformly (with replacement) from the rows of `data`."""
        n = next(iter(data.values())).shape[0]
        idx = jax.random.randint(key, (self.config.batch_size,), 0, n)
        return {k: v[idx] for k, v in data.items()}

    def policy(self, state: Any, data: Mapping[str, np.ndarray] | None = None, **metadata) -> NumpyPolicy:
        """The evaluation policy in NumPy (its `mean_action` is the deterministic one)."""
        # Copies, not views: the state's buffers are donated to the next update call.
        params = jax.tree_util.tree_map(np.array, self.actor_params(state))
        norm = self.obs_normalisation(data) if data is not None else None
        return NumpyPolicy.of_kind(
            self.policy_kind,
            params,
            obs_mean=None if norm is None else np.asarray(norm[0], np.float32),
            obs_std=None if norm is None else np.asarray(norm[1], np.float32),
            metadata=metadata,
        )


def observation_stats(obs: np.ndarray, eps: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std + eps) per dimension, as TD3+BC and DemoDICE standardise states."""
    obs = np.asarray(obs, np.float64)
    return obs.mean(0).astype(np.float32), (obs.std(0) + eps).astype(np.float32)


# ---------------------------------------------------------------- the updates


def _update_once(learner: Learner, data: Batch, carry):
    key, k_batch = jax.random.split(carry["key"])
    state, info = learner.update(carry["learner"], learner.sample(k_batch, data))
    return {"learner": state, "key": key}, info


def _zero_metrics(learner: Learner, data: Batch, carry):
    shapes = jax.eval_shape(lambda c: _update_once(learner, data, c)[1], carry)
    return jax.tree_util.tree_map(lambda s: jnp.zeros((), jnp.float32), shapes)


def _add_metrics(totals, info):
    return jax.tree_util.tree_map(lambda t, x: t + x.astype(jnp.float32), totals, info)


@partial(jax.jit, static_argnames=("learner",), donate_argnums=(0,))
def _fused(carry, data: Batch, n, learner: Learner):
    """`n` updates in one call; returns the sum of each metric over them.

    `n` is traced, not static: one compilation serves every chunk length (the last
    chunk of a run is often shorter, and compiling costs seconds on a CPU).
    """

    def body(_, loop):
        carry, totals = loop
        carry, info = _update_once(learner, data, carry)
        return carry, _add_metrics(totals, info)

    return jax.lax.fori_loop(0, n, body, (carry, _zero_metrics(learner, data, carry)))


@partial(jax.jit, static_argnames=("learner",), donate_argnums=(0, 1))
def _single_summed(carry, totals, data: Batch, learner: Learner):
    carry, info = _update_once(learner, data, carry)
    return carry, _add_metrics(totals, info)


@partial(jax.jit, static_argnames=("learner",), donate_argnums=(0,))
def _single(carry, data: Batch, learner: Learner):
    return _update_once(learner, data, carry)


def _chunk(carry, data: Batch, n: int, learner: Learner, fused: bool):
    """`n` updates, fused in one call or one call each; returns the metrics' means."""
    if fused:
        carry, totals = _fused(carry, data, jnp.int32(n), learner=learner)
    else:
        carry, totals = _single(carry, data, learner=learner)
        totals = {k: jnp.asarray(v, jnp.float32) for k, v in totals.items()}
        for _ in range(n - 1):  # dispatch is asynchronous: Python runs ahead of the updates
            carry, totals = _single_summed(carry, totals, data, learner=learner)
    return carry, {k: float(v) / n for k, v in jax.device_get(totals).items()}


def default_fused() -> bool:
    """Fuse updates into one loop per jit call unless `OTPIPE_FUSED=0`.

    On a GPU fusing is the point.  On this 2-core CPU it depends on the load: XLA:CPU
    runs a loop body on one thread while a lone jitted update spreads its matmuls over
    both cores, so with both cores idle one call per update was measured up to ~1.7x
    faster, while with the other core busy (background jobs) fusing was 1.1x faster.
    `make bench` measures both on the machine at hand.
    """
    return os.environ.get("OTPIPE_FUSED", "1") != "0"


def _start(learner: Learner, data: Mapping[str, np.ndarray], seed: int):
    host = {k: np.asarray(v) for k, v in data.items()}
    k_init, k_loop = jax.random.split(jax.random.PRNGKey(seed))
    state = learner.init(k_init, host["observation"].shape[-1], host["action"].shape[-1], host)
    device = {k: jax.device_put(v) for k, v in host.items()}
    return {"learner": state, "key": k_loop}, device, host


# ---------------------------------------------------------------- checkpoints

_CHECKPOINT = re.compile(r"step_(\d+)\.safetensors$")


def checkpoint_path(checkpoint_dir: str | Path, step: int) -> Path:
    return Path(checkpoint_dir) / f"step_{step:09d}.safetensors"


def latest_checkpoint(checkpoint_dir: str | Path) -> Path | None:
    found = [(int(m.group(1)), p) for p in Path(checkpoint_dir).glob("step_*.safetensors") if (m := _CHECKPOINT.search(p.name))]
    return max(found)[1] if found else None


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = dataclasses.asdict(obj)
    return json.loads(json.dumps(obj, sort_keys=True, default=str))


def fingerprint(learner: Learner, data: Mapping[str, np.ndarray], seed: int, extra: Mapping | None = None) -> dict:
    """What must match for a checkpoint to be continued."""
    shapes = {k: list(np.shape(v)) for k, v in sorted(data.items())}
    return _jsonable({"learner": learner.name, "config": learner.config, "seed": seed, "data": shapes, **(extra or {})})


def _at_least_1d(tree):
    # otpipe.checkpoint.save stores 0-d arrays with shape (1,) (np.ascontiguousarray),
    # so scalars (step counts, optimiser counts) travel as explicit 1-element arrays.
    return jax.tree_util.tree_map(lambda x: np.reshape(np.asarray(x), (-1,)) if np.ndim(x) == 0 else x, tree)


def _save(checkpoint_dir: Path, carry, step: int, history: History, run: dict) -> None:
    path = checkpoint_path(checkpoint_dir, step)
    checkpoint.save(path, _at_least_1d(carry), {"step": step, "run": run, "history": history})
    for old in Path(checkpoint_dir).glob("step_*.safetensors"):
        if old != path and _CHECKPOINT.search(old.name):
            old.unlink(missing_ok=True)


def _resume(checkpoint_dir: Path, carry, steps: int, run: dict):
    path = latest_checkpoint(checkpoint_dir)
    if path is None:
        return carry, 0, []
    meta = checkpoint.read_metadata(path)
    if meta.get("run") != run:
        raise ValueError(
            f"{path}: written by another run ({meta.get('run')}); expected {run}. "
            "Use another output folder, or delete its checkpoints to start over."
        )
    if meta["step"] > steps:
        raise ValueError(f"{path}: already trained {meta['step']} steps, more than the {steps} asked for")
    restored = checkpoint.load(path, _at_least_1d(carry))
    restored = jax.tree_util.tree_map(lambda saved, like: np.reshape(saved, np.shape(like)), restored, carry)
    return restored, int(meta["step"]), list(meta["history"])


# ---------------------------------------------------------------- the loops


def _check_every(name: str, every: int | None, log_every: int) -> None:
    if every is not None and (every <= 0 or every % log_every):
        raise ValueError(f"{name}={every} must be a positive multiple of log_every={log_every}")


def train_offline(
    learner: Learner,
    data: Mapping[str, np.ndarray],
    steps: int,
    *,
    seed: int = 0,
    log_every: int = 1000,
    on_log: Callable[[dict], None] | None = None,
    checkpoint_dir: str | Path | None = None,
    checkpoint_every: int | None = None,
    eval_fn: Callable[[Any, int], Mapping[str, float]] | None = None,
    eval_every: int | None = None,
    run_info: Mapping | None = None,
    fused: bool | None = None,
) -> tuple[Any, History]:
    """Train `learner` for `steps` updates on `data`; returns (learner state, history).

    `history` has one record per chunk of `log_every` updates (the last chunk may be
    shorter): `{"step": ..., <mean of each metric over the chunk>, "time/updates_per_s"}`
    plus whatever `eval_fn(state, step)` returns at every `eval_every` steps and at the
    end.  With `checkpoint_dir` the full state is saved every `checkpoint_every` steps
    and at the end, and a run whose fingerprint (learner, config, seed, data shapes,
    `run_info`) matches continues from the latest checkpoint there.

    `fused` runs each chunk as one jit call (a `lax.fori_loop` over its updates);
    `False` makes one jit call per update, batches still drawn inside jit and metrics
    summed on the device.  Both run the same updates; `None` picks `default_fused()`.
    """
    fused = default_fused() if fused is None else fused
    if steps < 0 or log_every <= 0:
        raise ValueError(f"steps ({steps}) must be >= 0 and log_every ({log_every}) > 0")
    _check_every("checkpoint_every", checkpoint_every, log_every)
    _check_every("eval_every", eval_every, log_every)
    if eval_every is not None and eval_fn is None:
        raise ValueError("eval_every needs an eval_fn")
    carry, device, host = _start(learner, data, seed)
    step, history = 0, []
    run = fingerprint(learner, host, seed, run_info)
    if checkpoint_dir is not None:
        checkpoint_dir = Path(checkpoint_dir)
        checkpoint_dir.mkdir(parents=True, exist_ok=True)
        carry, step, history = _resume(checkpoint_dir, carry, steps, run)

    def due(every: int | None) -> bool:
        return every is not None and (step % every == 0 or step == steps)

    while step < steps:
        n = min(log_every, steps - step)
        t0 = time.perf_counter()
        carry, info = _chunk(carry, device, n, learner, fused)  # waits for the chunk
        elapsed = time.perf_counter() - t0
        step += n
        record = {"step": step, **{k: float(v) for k, v in info.items()}, "time/updates_per_s": n / elapsed}
        if eval_fn is not None and due(eval_every):
            record.update({k: float(v) for k, v in eval_fn(carry["learner"], step).items()})
        history.append(record)
        if checkpoint_dir is not None and (due(checkpoint_every) or step == steps):
            _save(checkpoint_dir, carry, step, history, run)
        if on_log is not None:
            on_log(record)
    return carry["learner"], history


def per_update_baseline(learner: Learner, data: Mapping[str, np.ndarray], steps: int, *, seed: int = 0) -> tuple[Any, list[dict]]:
    """The updates `train_offline` runs (same seed, same batches), one jit call each.

    Returns the final learner state and every update's metrics.
    """
    carry, device, _ = _start(learner, data, seed)
    infos = []
    for _ in range(steps):
        carry, info = _single(carry, device, learner=learner)
        infos.append(info)
    return jax.block_until_ready(carry)["learner"], [{k: float(v) for k, v in i.items()} for i in jax.device_get(infos)]


def measure_rates(
    learner: Learner,
    data: Mapping[str, np.ndarray],
    *,
    updates: int = 500,
    repeats: int = 3,
    seed: int = 0,
) -> dict[str, float]:
    """Updates per second, fused and one jit call per update, compilation excluded.

    The two alternate `repeats` times and each reports its median, so that a load
    that comes and goes on a shared machine affects both alike.
    """
    carry, device, _ = _start(learner, data, seed)
    rates = {True: [], False: []}
    for fused in rates:  # compile and warm up
        carry, _ = _chunk(carry, device, 2, learner, fused)
    for _ in range(repeats):
        for fused in rates:
            t0 = time.perf_counter()
            carry, _ = _chunk(carry, device, updates, learner, fused)
            rates[fused].append(updates / (time.perf_counter() - t0))
    fused, single = float(np.median(rates[True])), float(np.median(rates[False]))
    return {"fused_updates_per_s": fused, "per_update_updates_per_s": single, "fused_speedup": fused / single}
