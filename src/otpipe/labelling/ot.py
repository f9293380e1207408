"""Optimal-transport reward labelling (OTR; Luo et al., ICLR 2023).

The pipeline, each stage replaceable on its own:

    atoms (`atoms`)  ->  cost (`costs.py`)  ->  plan (`sinkhorn/`)
      ->  per-step cost  c_t = sum_j P_tj C_tj  ->  squashing  r_t = alpha exp(-beta T c_t / d)

An episode of T atoms (weights 1/T) is matched against an expert trajectory of T_e
atoms (weights 1/T_e) by entropic OT at absolute epsilon, solved to convergence.  With
several experts each episode keeps the rewards of the expert giving it the largest
reward sum.  Unlike the reference implementation, episodes are not padded to 1000
atoms of weight 1/1000 (which leaves short episodes with mass T/1000 and a balanced
solver that cannot converge); the scale uses the real T, so for T = 1000 the two agree.

`ot_label` returns an `OTResult` with the rewards and, per episode and expert, whether
the solve converged; `ot_rewards` returns only the rewards and warns
(`OTConvergenceWarning`) about every episode whose plan did not converge.
`label_dataset_ot` labels a whole `Dataset` and returns per-row rewards in table order.

Shapes: episodes and experts are padded with zero-weight atoms to a few bucket lengths
(powers of two up to `pad_multiple`, multiples of it above) so that jit compiles a few
shapes only.  The experts share one bucket, their longest's: a compiled program per
pair of buckets made ten experts of eight lengths eight times the programs, more than
a process may map (see `otpipe.devices`), at the price of solving short experts
against padding.  All episodes of one bucket are solved against all experts in one
compiled call (`_solve_bucket`), their episodes split over the local devices with
`shard_map`; a shard of a dataset is labelled by as many calls as it has length
buckets (usually one or two).
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pyarrow as pa
from jax import lax

from otpipe.data.schema import Dataset, vectors_to_numpy
from otpipe.labelling.configs import ATOM_KINDS, OTConfig
from otpipe.labelling.costs import CostFn, get_cost
from otpipe.labelling.sinkhorn import DEFAULT_THRESHOLD, SinkhornOutput

MAX_BATCH_ELEMENTS = 1 << 26  # cost-matrix entries per vmapped group (256 MB of float32)


class OTConvergenceWarning(RuntimeWarning):
    """Some episode's transport plan did not reach the marginal-error threshold."""


# ---------------------------------------------------------------------------- config


# ----------------------------------------------------------------------------- atoms


def atoms(
    observations: np.ndarray,
    actions: np.ndarray | None = None,
    next_observations: np.ndarray | None = None,
    kind: str = "obs",
) -> np.ndarray:
    """The `(T, d)` float32 atoms of one or more episodes' transitions.

    `obs` (the published choice) uses s_t; `obs+action` concatenates [s_t, a_t];
    `obs+next_obs` concatenates [s_t, s_{t+1}].
    """
    if kind not in ATOM_KINDS:
        raise ValueError(f"unknown atom kind {kind!r}; expected one of {ATOM_KINDS}")
    obs = np.asarray(observations, np.float32)
    if obs.ndim != 2:
        raise ValueError(f"observations must be (T, obs_dim), got shape {obs.shape}")
    if kind == "obs":
        return obs
    other_name, other = ("actions", actions) if kind == "obs+action" else ("next_observations", next_observations)
    if other is None:
        raise ValueError(f"atom kind {kind!r} needs {other_name}")
    other = np.asarray(other, np.float32)
    if other.ndim != 2 or len(other) != len(obs):
        raise ValueError(f"{other_name} must be ({len(obs)}, dim), got shape {other.shape}")
    return np.concatenate([obs, other], axis=1)


# ------------------------------------------------------------------------- squashing


def exp_squashing(
    step_cost: np.ndarray, *, length: int, dim: int, alpha: float, beta: float, divide_by_dim: bool = True
):
    """`alpha * exp(-beta * T * c_t / d)`: T * c_t is the expected cost of step t's matches."""
    scale = length / dim if divide_by_dim else length
    return alpha * np.exp(-beta * scale * step_cost)


def linear_squashing(step_cost: np.ndarray, *, alpha: float, **_: Any):
    """`alpha * (-c_t)` (published with alpha = 10).  c_t carries the step's mass 1/T."""
    return alpha * -step_cost


SQUASHINGS: dict[str, Callable[..., np.ndarray]] = {"exp": exp_squashing, "linear": linear_squashing}


# --------------------------------------------------------------------------- results


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.asarray(array)
    array.setflags(write=False)
    return array


@dataclasses.dataclass(frozen=True)
class OTResult:
    """Rewards of `ot_label` and how every (episode, expert) solve went.

    rewards, step_costs: per episode, `(T_i,)` float32, for the chosen expert.
    chosen_expert: `(n_episodes,)` index of the expert with the largest reward sum.
    reward_sums: `(n_episodes, n_experts)` reward sum against every expert.
    converged, iterations, marginal_error: `(n_episodes, n_experts)` solver reports.
    """

    rewards: tuple[np.ndarray, ...]
    step_costs: tuple[np.ndarray, ...]
    chosen_expert: np.ndarray
    reward_sums: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    marginal_error: np.ndarray
    config: OTConfig

    @property
    def all_converged(self) -> bool:
        return bool(self.converged.all())

    @property
    def not_converged(self) -> np.ndarray:
        """Indices of episodes with at least one non-converged expert solve."""
        return np.flatnonzero(~self.converged.all(axis=1))

    def flat_rewards(self) -> np.ndarray:
        """All rewards concatenated in episode order (one per transition)."""
        return np.concatenate(self.rewards) if self.rewards else np.zeros(0, np.float32)

    def warn_if_not_converged(self, stacklevel: int = 2) -> None:
        bad = self.not_converged
        if len(bad) == 0:
            return
        shown = ", ".join(str(i) for i in bad[:20]) + (", ..." if len(bad) > 20 else "")
        worst = float(np.nanmax(np.where(self.converged, -np.inf, self.marginal_error)))
        threshold = self.config.threshold or DEFAULT_THRESHOLD
        budget = "fixed" if self.config.threshold is None else "max_iterations"
        warnings.warn(
            f"OT plan did not converge for {len(bad)} of {len(self.rewards)} episodes "
            f"(L1 marginal error above {threshold:g} after {budget} {self.config.max_iterations}; "
            f"worst {worst:.3g}): episodes [{shown}]; "
            "ot_label() reports converged / iterations / marginal_error per episode and expert",
            OTConvergenceWarning,
            stacklevel=stacklevel + 1,
        )


# --------------------------------------------------------------------------- solving


def bucket_length(n: int, pad_multiple: int = 64) -> int:
    """Padded length for n atoms: the next power of two up to `pad_multiple`, then its next multiple."""
    if n <= pad_multiple:
        return 1 << max(0, int(n - 1).bit_length())
    return -(-n // pad_multiple) * pad_multiple


def _pad(points: np.ndarray, length: int) -> tuple[np.ndarray, np.ndarray]:
    """Zero-pad to `length` atoms; the weights are uniform on the real atoms, 0 on the padding."""
    n, d = points.shape
    padded = np.zeros((length, d), np.float32)
    padded[:n] = points
    weights = np.zeros(length, np.float32)
    weights[:n] = 1.0 / n
    return padded, weights


def _buckets(clouds: Sequence[np.ndarray], pad_multiple: int) -> dict[int, list[int]]:
    """Indices of the clouds by padded length, in order."""
    buckets: dict[int, list[int]] = {}
    for i, cloud in enumerate(clouds):
        buckets.setdefault(bucket_length(len(cloud), pad_multiple), []).append(i)
    return buckets


def _stack_padded(clouds: Sequence[np.ndarray], length: int) -> tuple[np.ndarray, np.ndarray]:
    pairs = [_pad(c, length) for c in clouds]
    return np.stack([p for p, _ in pairs]), np.stack([w for _, w in pairs])


@functools.cache
def _episode_mesh() -> jax.sharding.Mesh:
    """A 1-D mesh over this process's devices: a call's episodes are split along it."""
    devices = jax.local_devices()
    return jax.make_mesh((len(devices),), ("episodes",), devices=devices)


def _split_over_devices() -> jax.sharding.NamedSharding:
    return jax.sharding.NamedSharding(_episode_mesh(), jax.sharding.PartitionSpec("episodes"))


@functools.partial(jax.jit, static_argnames=("cost_fn", "solver", "batch"))
def _solve_bucket(xs, ws, valid, ys, bs, epsilon, *, cost_fn: CostFn, solver, batch: int):
    """Per-step costs of padded episodes `xs (N, n, d)` against padded experts `ys (E, m, d)`.

    One compiled call: `shard_map` splits the N episodes over the local devices, and
    each device runs its episodes one group of `batch` after another (`lax.map`)
    against every expert in turn.  A group of one is solved without `vmap`: a vmapped
    while loop selects its whole state every iteration and runs until its slowest
    member converges, which made the Anderson solver ~30% slower per episode on CPU;
    such a solve is also skipped outright (`lax.cond`) where `valid` marks filler.
    Returns `(step_cost (N, E, n), iterations, marginal_error, converged (N, E))`.
    """

    def one(x, a, y, b):
        cost = cost_fn(x, y)
        out: SinkhornOutput = solver(cost, a, b, epsilon)
        step_cost = jnp.sum(jnp.exp(out.log_plan(cost, epsilon)) * cost, axis=1)
        return step_cost, out.iterations, out.marginal_error, out.converged

    def against_experts(solve_group):
        return lambda group: lax.map(lambda yb: solve_group(*group, *yb), (ys, bs))

    if batch == 1:

        def solve_group(x, a, ok, y, b):
            solved = lambda: jax.tree.map(lambda v: v[None], one(x[0], a[0], y, b))  # noqa: E731
            skipped = lambda: jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(solved))  # noqa: E731
            return lax.cond(ok[0], solved, skipped)

        def per_device(xs, ws, valid):
            groups = (xs[:, None], ws[:, None], valid[:, None])
            out = lax.map(against_experts(solve_group), groups)  # (N_local, E, 1, ...)
            return jax.tree.map(lambda v: v[:, :, 0], out)

    else:

        def solve_group(x, a, ok, y, b):
            return jax.vmap(lambda x, a: one(x, a, y, b))(x, a)

        def per_device(xs, ws, valid):
            shape = (-1, batch)
            groups = (xs.reshape(shape + xs.shape[1:]), ws.reshape(shape + ws.shape[1:]), valid.reshape(shape))
            out = lax.map(against_experts(solve_group), groups)  # (groups, E, batch, ...)
            return jax.tree.map(lambda v: jnp.swapaxes(v, 1, 2).reshape((-1,) + v.shape[1:2] + v.shape[3:]), out)

    spec = jax.sharding.PartitionSpec("episodes")
    sharded = jax.shard_map(
        per_device, mesh=_episode_mesh(), in_specs=(spec, spec, spec), out_specs=spec, check_vma=False
    )
    return sharded(xs, ws, valid)


def _call_size(count: int, batch: int, devices: int) -> int:
    """Episodes per call: `count` rounded up to a power of two (few compiled shapes), then
    to a multiple of `batch * devices`; the filler is skipped (or, in a vmapped group,
    a copy that converges with its group)."""
    unit = batch * devices
    return -(-(1 << max(0, (count - 1).bit_length())) // unit) * unit


def _as_clouds(name: str, clouds: Sequence[np.ndarray]) -> list[np.ndarray]:
    if isinstance(clouds, np.ndarray) and clouds.ndim == 2:
        raise TypeError(f"{name} must be a sequence of (T, d) arrays, got a single array; wrap it in a list")
    out = [np.asarray(c, np.float32) for c in clouds]
    if not out:
        raise ValueError(f"{name} is empty")
    for i, c in enumerate(out):
        if c.ndim != 2 or c.shape[0] == 0:
            raise ValueError(f"{name}[{i}] must be a non-empty (T, d) array, got shape {c.shape}")
        if not np.isfinite(c).all():
            raise ValueError(f"{name}[{i}] has NaN or inf")
    return out


def _solve_all(episodes, experts, config: OTConfig, cost_fn: CostFn, solver):
    """Step costs and reports of every (episode, expert) pair, one compiled call per
    episode length bucket: `(step_costs[i][e], iterations, marginal_error, converged)`."""
    shape = (len(episodes), len(experts))
    converged, iterations = np.zeros(shape, bool), np.zeros(shape, np.int64)
    marginal_error = np.zeros(shape, np.float64)
    step_costs: list[list[np.ndarray | None]] = [[None] * len(experts) for _ in episodes]
    devices = len(jax.local_devices())
    batch_size = config.batch_size or (1 if jax.default_backend() == "cpu" else 16)
    episode_buckets = _buckets(episodes, config.pad_multiple)

    m = max(bucket_length(len(expert), config.pad_multiple) for expert in experts)
    ys, bs = _stack_padded(experts, m)  # one expert bucket (the module's docstring says why)
    for n, members in episode_buckets.items():
        batch = max(1, min(batch_size, MAX_BATCH_ELEMENTS // (n * m), 1 << (len(members) - 1).bit_length()))
        size = _call_size(len(members), batch, devices)
        # Filler repeats the first member, so a vmapped group converges as fast as without
        # it; shard_map takes its inputs as they lie.
        rows = np.concatenate([members, np.full(size - len(members), members[0])])
        xs, ws = _stack_padded([episodes[i] for i in rows], n)
        xs, ws, valid = jax.device_put((xs, ws, np.arange(size) < len(members)), _split_over_devices())
        outs = _solve_bucket(xs, ws, valid, ys, bs, config.epsilon, cost_fn=cost_fn, solver=solver, batch=batch)
        costs, its, errs, convs = jax.device_get(outs)
        for row, i in enumerate(members):
            step_costs[i] = [np.asarray(costs[row, e, : len(episodes[i])], np.float32) for e in range(len(experts))]
            iterations[i], marginal_error[i], converged[i] = its[row], errs[row], convs[row]
    return step_costs, iterations, marginal_error, converged


def _label(
    episodes: Sequence[np.ndarray],
    experts: Sequence[np.ndarray],
    config: OTConfig,
    solver: Callable[..., SinkhornOutput] | None,
) -> OTResult:
    episodes = _as_clouds("episodes", episodes)
    experts = _as_clouds("experts", experts)
    dims = {c.shape[1] for c in episodes + experts}
    if len(dims) != 1:
        raise ValueError(f"episodes and experts must share one atom dimension, got {sorted(dims)}")
    (dim,) = dims
    solver = config.solver() if solver is None else solver
    cost_fn = get_cost(config.cost)
    squash = functools.partial(
        SQUASHINGS[config.squashing], dim=dim, alpha=config.alpha, beta=config.beta, divide_by_dim=config.divide_by_dim
    )

    step_costs, iterations, marginal_error, converged = _solve_all(episodes, experts, config, cost_fn, solver)
    reward_sums = np.zeros((len(episodes), len(experts)), np.float64)
    rewards, chosen_costs = [], []
    for i, per_expert in enumerate(step_costs):
        length = len(episodes[i])
        squashed = [np.asarray(squash(c.astype(np.float64), length=length), np.float32) for c in per_expert]
        reward_sums[i] = [np.sum(r, dtype=np.float64) for r in squashed]
        best = int(np.argmax(reward_sums[i]))  # ties keep the first expert
        rewards.append(squashed[best])
        chosen_costs.append(per_expert[best])
    chosen = np.argmax(reward_sums, axis=1)

    return OTResult(
        rewards=tuple(_frozen(r) for r in rewards),
        step_costs=tuple(_frozen(c) for c in chosen_costs),
        chosen_expert=_frozen(chosen),
        reward_sums=_frozen(reward_sums),
        converged=_frozen(converged),
        iterations=_frozen(iterations),
        marginal_error=_frozen(marginal_error),
        config=config,
    )


def ot_label(
    episodes: Sequence[np.ndarray],
    experts: Sequence[np.ndarray],
    *,
    epsilon: float = OTConfig.epsilon,
    alpha: float = OTConfig.alpha,
    beta: float = OTConfig.beta,
    cost: str | CostFn = OTConfig.cost,
    squashing: str = OTConfig.squashing,
    divide_by_dim: bool = OTConfig.divide_by_dim,
    threshold: float | None = OTConfig.threshold,
    max_iterations: int = OTConfig.max_iterations,
    check_every: int | None = OTConfig.check_every,
    algorithm: str = OTConfig.algorithm,
    pad_multiple: int = OTConfig.pad_multiple,
    batch_size: int | None = OTConfig.batch_size,
    solver: Callable[..., SinkhornOutput] | None = None,
) -> OTResult:
    """OT rewards of `episodes` (each a `(T_i, d)` array of atoms) against `experts`.

    Returns an `OTResult`: one `(T_i,)` float32 reward array per episode plus, per
    episode and expert, `converged`, `iterations` and `marginal_error`, and the
    `chosen_expert` (largest reward sum).  Never warns; inspect `converged`.

    `cost` is a name in `costs.COSTS` or a JAX function `(x, y) -> (n, m)`; `solver`
    replaces the one `algorithm` picks (see `OTConfig`) with any pure-JAX callable
    `(cost_matrix, a, b, epsilon) -> SinkhornOutput`.  Both are
    static jit arguments: pass the same (hashable) object each time, not a fresh
    lambda, or every call compiles again.
    """
    config = OTConfig(
        epsilon=epsilon,
        alpha=alpha,
        beta=beta,
        cost=cost,
        squashing=squashing,
        divide_by_dim=divide_by_dim,
        threshold=threshold,
        max_iterations=max_iterations,
        check_every=check_every,
        algorithm=algorithm,
        pad_multiple=pad_multiple,
        batch_size=batch_size,
    )
    return _label(episodes, experts, config, solver)


def ot_rewards(
    episodes: Sequence[np.ndarray],
    experts: Sequence[np.ndarray],
    *,
    epsilon: float = OTConfig.epsilon,
    alpha: float = OTConfig.alpha,
    beta: float = OTConfig.beta,
    cost: str | CostFn = OTConfig.cost,
    **options: Any,
) -> list[np.ndarray]:
    """OT rewards, one `(T_i,)` float32 array per episode.

    `options` are the rest of `ot_label`'s keywords (squashing, threshold,
    max_iterations, solver, ...).  Warns with `OTConvergenceWarning`, naming the
    episodes, when any plan did not converge; `ot_label` has the per-episode reports.
    """
    result = ot_label(episodes, experts, epsilon=epsilon, alpha=alpha, beta=beta, cost=cost, **options)
    result.warn_if_not_converged()
    return list(result.rewards)


# ---------------------------------------------------------------------------- datasets


def _dataset_atoms(source: Dataset | pa.Table, kind: str) -> list[np.ndarray]:
    """Per-episode atoms of a `Dataset` or a contract table, split at `episode_id` changes."""
    table = source.table if isinstance(source, Dataset) else source
    column = lambda name: vectors_to_numpy(table.column(name))  # noqa: E731
    everything = atoms(
        column("observation"),
        column("action") if kind == "obs+action" else None,
        column("next_observation") if kind == "obs+next_obs" else None,
        kind=kind,
    )
    if "episode_id" not in table.column_names:
        return [everything]
    ids = table.column("episode_id").to_numpy()
    starts = np.flatnonzero(np.concatenate([[True], ids[1:] != ids[:-1]]))
    return np.split(everything, starts[1:])


def _expert_atoms(experts, kind: str) -> list[np.ndarray]:
    """Experts given as a Dataset/table (each episode is one expert), arrays of atoms, or a list of those."""
    if isinstance(experts, np.ndarray) and experts.ndim == 2:
        return [np.asarray(experts, np.float32)]
    if isinstance(experts, (Dataset, pa.Table)):
        return _dataset_atoms(experts, kind)
    out: list[np.ndarray] = []
    for item in experts:
        is_table = isinstance(item, (Dataset, pa.Table))
        out.extend(_dataset_atoms(item, kind) if is_table else [np.asarray(item, np.float32)])
    return out


def ot_label_dataset(dataset: Dataset, experts, config: OTConfig | None = None, *, solver=None) -> OTResult:
    """`ot_label` over every episode of `dataset` (in table order) against `experts`.

    `experts` is a `Dataset` or contract table (every episode in it is one expert), a
    `(T_e, d)` array of ready-made atoms, or a list mixing those.
    """
    config = config or OTConfig()
    episodes = _dataset_atoms(dataset, config.atoms)
    return _label(episodes, _expert_atoms(experts, config.atoms), config, solver)


def label_dataset_ot(dataset: Dataset, experts, config: OTConfig | None = None, *, solver=None) -> np.ndarray:
    """Per-row float32 OT rewards for `dataset`, in table order; warns on non-convergence."""
    result = ot_label_dataset(dataset, experts, config, solver=solver)
    result.warn_if_not_converged()
    return result.flat_rewards()
