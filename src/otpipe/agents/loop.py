"""The offline training loop every learner shares, for one seed or several seeds at once.

The dataset goes on the device once and batches are drawn inside jit
(`jax.random.randint` row indices), so no data crosses from the host per update.

Seeds train as a *stack*: their train states and batch keys are stacked on a leading
seed axis and one compiled program updates them all (`jax.vmap` of the learner's
update; the data is shared, not copied per seed).  The update count `steps` of a
train state is the same for every seed, so the stack holds it once, unbatched: a
`lax.cond` on it (TD3+BC's delayed actor update) stays a branch instead of becoming
a select that runs both sides.  A stack of one seed is updated without the vmap,
so a seed trained alone runs the plain update.  With several devices the seed axis
is split over them (`place`) and each device updates its own seeds in a `shard_map`
(`_each_device`): a device with one seed runs that plain update, so a stack of one
seed per device ends bit for bit where each seed trained alone would.
`seed_groups` says which seeds train together by default.

Updates run in chunks of `log_every`; each chunk returns, per seed, the mean of every
metric over its updates (one history record each).  A chunk runs either fused, as
one jit call over a `lax.fori_loop` of its updates, or as one jit call per update
with the metrics summed on the device; both run the same updates (`default_fused`
says which is the default).  After every chunk the metrics and the whole train state
of every seed are checked for NaN and inf: a diverged training stops with
`TrainingDiverged` before anything of that chunk is saved.  A stop request
(`otpipe.stopping`: Ctrl-C, SIGTERM) ends it after the chunk it is in, with
`stopping.Stopped`, every seed's checkpoint saved at that step.

Checkpoints are per seed, in each seed's own folder, in one format whether the seed
trained alone or in a stack: the seed's train state and batch key (safetensors, no
pickle) plus, in their metadata, the step, the history so far and a fingerprint of
the run (learner, config, seed, data shapes and whatever the caller adds).  The two
latest are kept.  A run started again with the same fingerprints continues from the
latest step every seed has a readable checkpoint of (a checkpoint that cannot be
read is skipped with a warning) and ends bit-for-bit where an uninterrupted run
with the same seeds stacked alike, on as many devices, would have (stacked otherwise,
the same to float tolerance).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from otpipe import checkpoint, stopping
from otpipe.agents.learner import Batch, Learner

History = list[dict[str, float]]
_SEEDS, _SHARED = PartitionSpec("seed"), PartitionSpec()  # split over a seed mesh, or whole on each device
EvalFn = Callable[[int, Any, int], Mapping[str, float]]  # (seed, train state, step) -> metrics
ELAPSED = "time/elapsed_s"  # a history record's: the training's time since step 0, resumes included


class TrainingDiverged(RuntimeError):
    """An update produced NaN or inf in a metric or in the train state."""


@dataclasses.dataclass
class StackRun:
    """What `train_stack` returns."""

    states: dict[int, Any]  # seed -> its final train state (NumPy arrays)
    histories: dict[int, History]  # seed -> every record since step 0, resumed ones included
    resumed_at: int  # the step this call started from: 0, or that of the checkpoints it resumed
    chunk_rates: list[float]  # each seed's updates/s in every chunk this call ran (the first compiles)
    elapsed_s: float  # the training's time since step 0: this call's and the resumed stretches'


# ---------------------------------------------------------------- stacks of seeds


def _seed_keys(seed: int) -> tuple[jax.Array, jax.Array]:
    """(the key that initialises `seed`'s train state, the start of its batch key stream)."""
    return tuple(jax.random.split(jax.random.PRNGKey(seed)))


def _next_key(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(the stream's next key, the key of this update's batch)."""
    return tuple(jax.random.split(key))


def batch_keys(seed: int, updates: int) -> list[jax.Array]:
    """The keys the loop draws the batches of `seed`'s first `updates` updates with."""
    key, keys = _seed_keys(seed)[1], []
    for _ in range(updates):
        key, k_batch = _next_key(key)
        keys.append(k_batch)
    return keys


def _carry(learner: Learner, host: Mapping[str, np.ndarray], seed: int) -> dict:
    """One seed's fresh loop state: its train state and its batch key stream."""
    k_init, k_loop = _seed_keys(seed)
    return {"learner": learner.init(k_init, host), "key": k_loop}


def _without_steps(carry: dict) -> dict:
    return {**carry, "learner": carry["learner"].replace(steps=None)}


def _with_steps(carry: dict, steps) -> dict:
    return {**carry, "learner": carry["learner"].replace(steps=steps)}


def stack_seeds(carries: Sequence[dict]) -> dict:
    """Per-seed loop states as one stack (seed axis 0; the shared update count once).

    A stack of one seed is that seed's loop state itself, without a seed axis: a seed
    trained alone runs exactly the plain update, bit for bit.
    """
    if len(carries) == 1:
        return jax.tree_util.tree_map(np.asarray, carries[0])
    steps = {int(c["learner"].steps) for c in carries}
    if len(steps) != 1:
        raise ValueError(f"seeds at different update counts {sorted(steps)} cannot train as one stack")
    stacked = jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *map(_without_steps, carries))
    return _with_steps(stacked, np.asarray(carries[0]["learner"].steps))


def _stack_of_one(carry: dict) -> dict:
    """One seed's loop state with a seed axis of 1 (`seed_of`'s inverse)."""
    return _with_steps(jax.tree_util.tree_map(lambda x: x[None], _without_steps(carry)), carry["learner"].steps)


def seed_of(stack: dict, i: int) -> dict:
    """The loop state of the stack's `i`-th seed."""
    if _alone(stack):
        return stack
    return _with_steps(jax.tree_util.tree_map(lambda x: x[i], _without_steps(stack)), stack["learner"].steps)


def _alone(stack: dict) -> bool:
    return stack["key"].ndim == 1  # one key, not a key per seed


def _width(stack: dict) -> int:
    return 1 if _alone(stack) else stack["key"].shape[0]


def seed_devices(width: int) -> list:
    """The local devices a stack of `width` seeds is split over: as many as divide it evenly."""
    devices = jax.local_devices()
    return devices[: math.gcd(width, len(devices))]


def place(stack: dict, data: Mapping[str, np.ndarray], devices: Sequence | None = None) -> tuple[dict, Batch]:
    """The stack and the data on `devices` (default `seed_devices`).

    With several devices (GPUs, or CPU cores made devices by
    `otpipe.devices.use_cpu_cores_as_devices`) the seed axis is split over them and the
    data copied to each, so that each device updates its own seeds (`_each_device`).
    """
    devices = list(devices or seed_devices(_width(stack)))
    if len(devices) == 1:
        return jax.device_put(stack, devices[0]), {k: jax.device_put(v, devices[0]) for k, v in data.items()}
    mesh = Mesh(np.array(devices), ("seed",))
    shardings = jax.tree_util.tree_map(lambda spec: NamedSharding(mesh, spec), _stack_spec(stack))
    return jax.device_put(stack, shardings), jax.device_put(dict(data), NamedSharding(mesh, _SHARED))


def _stack_spec(stack: dict) -> dict:
    """The stack's partition over a seed mesh: every leaf by seed, the shared update count whole."""
    return _with_steps(jax.tree_util.tree_map(lambda _: _SEEDS, _without_steps(stack)), _SHARED)


def _mesh_of(stack: dict) -> Mesh | None:
    """The mesh `place` split the stack's seeds over, or None for a stack on one device."""
    sharding = getattr(stack["key"], "sharding", None)
    return sharding.mesh if isinstance(sharding, NamedSharding) and sharding.mesh.size > 1 else None


def _each_device(fn: Callable, mesh: Mesh | None, *arg_specs: PartitionSpec) -> Callable:
    """`fn(stack, *args) -> (stack, per_seed)` run by every device of `mesh` on its own seeds.

    `per_seed` is any tree whose leaves have the seed axis first; `arg_specs` say how
    each of `args` is split (`_SEEDS`) or shared (`_SHARED`).  Each device runs `fn` on
    its block of seeds with no exchange between devices; a block of one seed is run as
    a stack of one, without the vmap.  XLA's automatic partitioning of the vmapped
    program, which this replaces, ran slower on a 2-core CPU (docs/benchmarks.md) and
    did not match a seed alone bit for bit.  Without a mesh, `fn` itself.
    """
    if mesh is None:
        return fn

    def local(stack, *args):
        if _width(stack) > 1:
            return fn(stack, *args)
        carry, per_seed = fn(seed_of(stack, 0), *args)
        return _stack_of_one(carry), per_seed

    def run(stack, *args):
        spec = _stack_spec(stack)
        mapped = jax.shard_map(local, mesh=mesh, in_specs=(spec, *arg_specs), out_specs=(spec, _SEEDS), check_vma=False)
        return mapped(stack, *args)

    return run


def _update_once(learner: Learner, data: Batch, carry):
    key, k_batch = _next_key(carry["key"])
    state, info = learner.update(carry["learner"], learner.sample(k_batch, data))
    return {"learner": state, "key": key}, info


def update_stack(learner: Learner, data: Batch, stack):
    """One update of every seed of the stack; metrics get a seed axis."""
    if _alone(stack):
        carry, info = _update_once(learner, data, stack)
        return carry, {k: v[None] for k, v in info.items()}
    axes = _with_steps(jax.tree_util.tree_map(lambda _: 0, _without_steps(stack)), None)
    return jax.vmap(partial(_update_once, learner, data), in_axes=(axes,), out_axes=(axes, 0))(stack)


def _zero_metrics(learner: Learner, data: Batch, stack):
    shapes = jax.eval_shape(lambda s: update_stack(learner, data, s)[1], stack)
    return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, jnp.float32), shapes)


def _add_metrics(totals, info):
    return jax.tree_util.tree_map(lambda t, x: t + x.astype(jnp.float32), totals, info)


def _finite(stack) -> jnp.ndarray:
    """Per seed: whether every float in its train state is finite."""
    ok = jnp.ones(_width(stack), bool)
    for leaf in jax.tree_util.tree_leaves(_without_steps(stack)["learner"]):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            ok = ok & jnp.isfinite(leaf.reshape(_width(stack), -1)).all(1)
    return ok


# ---------------------------------------------------------------- the compiled updates


@partial(jax.jit, static_argnames=("learner", "mesh"), donate_argnums=(0,))
def _fused(stack, data: Batch, n, learner: Learner, mesh: Mesh | None = None):
    """`n` updates of the stack in one call; the sum of each metric over them per seed,
    and whether each seed's state is finite after them.

    `n` is traced, not static: one compilation serves every chunk length (the last
    chunk of a run is often shorter, and compiling costs seconds on a CPU).
    """

    def chunk(stack, data, n):
        def body(_, loop):
            stack, totals = loop
            stack, info = update_stack(learner, data, stack)
            return stack, _add_metrics(totals, info)

        stack, totals = jax.lax.fori_loop(0, n, body, (stack, _zero_metrics(learner, data, stack)))
        return stack, (totals, _finite(stack))

    stack, (totals, finite) = _each_device(chunk, mesh, _SHARED, _SHARED)(stack, data, n)
    return stack, totals, finite


@partial(jax.jit, static_argnames=("learner", "mesh"), donate_argnums=(0, 1))
def _single_summed(stack, totals, data: Batch, learner: Learner, mesh: Mesh | None = None):
    def update(stack, totals, data):
        stack, info = update_stack(learner, data, stack)
        return stack, _add_metrics(totals, info)

    return _each_device(update, mesh, _SEEDS, _SHARED)(stack, totals, data)


@partial(jax.jit, static_argnames=("learner", "mesh"), donate_argnums=(0,))
def _single(stack, data: Batch, learner: Learner, mesh: Mesh | None = None):
    return _each_device(lambda stack, data: update_stack(learner, data, stack), mesh, _SHARED)(stack, data)


_finite_jit = jax.jit(_finite)


def run_chunk(stack, data: Batch, n: int, learner: Learner, fused: bool):
    """`n` updates, fused in one call or one call each; the metrics' means per seed
    (arrays over the seed axis) and whether each seed's state is finite."""
    mesh = _mesh_of(stack)
    if fused:
        stack, totals, finite = _fused(stack, data, jnp.int32(n), learner=learner, mesh=mesh)
    else:
        stack, totals = _single(stack, data, learner=learner, mesh=mesh)
        totals = {k: jnp.asarray(v, jnp.float32) for k, v in totals.items()}
        for _ in range(n - 1):  # dispatch is asynchronous: Python runs ahead of the updates
            stack, totals = _single_summed(stack, totals, data, learner=learner, mesh=mesh)
        finite = _finite_jit(stack)
    totals, finite = jax.device_get((totals, finite))
    return stack, {k: np.asarray(v, np.float64) / n for k, v in totals.items()}, np.asarray(finite)


def default_fused() -> bool:
    """Fuse updates into one loop per jit call unless `OTPIPE_FUSED=0`.

    On a GPU fusing is the point.  On a 2-core CPU it depends on the load: XLA:CPU
    runs a loop body on one thread while a lone jitted update spreads its matmuls over
    both cores, so with both cores idle one call per update was seen faster, and with
    the other core busy fusing was.  `python -m benchmarks.train` measures both.
    """
    return os.environ.get("OTPIPE_FUSED", "1") != "0"


def seed_groups(learner: Learner, seeds: Sequence[int]) -> list[list[int]]:
    """The stacks `seeds` train in by default, one after another; `OTPIPE_STACKED=1`
    (one stack of all) or `0` (one seed at a time) decides instead.

    On accelerators, one stack: one seed's small matmuls leave most of a GPU idle,
    which a stack fills.  On a CPU seen as one device, one seed at a time: there a
    stack made about as many seed-updates per second as one seed (one seed's update
    already keeps the cores busy).  On a CPU whose cores are devices (`otpipe` and the
    Prefect tasks make them so) the seeds split over the cores: a learner that
    `stacks_on_cpu` trains them all in one stack; the others (DemoDICE, whose vmapped
    update runs slower than one seed's) in stacks of one seed per core, where each
    core runs the plain update.  Measured by `python -m benchmarks.train`
    (docs/benchmarks.md).
    """
    seeds = [int(s) for s in seeds]
    forced = os.environ.get("OTPIPE_STACKED")
    if forced is not None:
        return [seeds] if forced != "0" else [[s] for s in seeds]
    if jax.default_backend() != "cpu":
        return [seeds]
    devices = len(jax.local_devices())
    if devices == 1:
        return [[s] for s in seeds]
    if learner.stacks_on_cpu:
        return [seeds]
    groups = [seeds[i : i + devices] for i in range(0, len(seeds), devices)]
    # a last group that cannot put one seed on each of its devices would stack on one
    return split_unless(groups, lambda group: len(seed_devices(len(group))) == len(group))


def split_unless(groups: list[list[int]], together: Callable[[list[int]], bool]) -> list[list[int]]:
    """`groups` in order, each that `together` rejects split into single seeds."""
    return [part for group in groups for part in ([group] if together(group) else [[s] for s in group])]


# ---------------------------------------------------------------- checkpoints

_CHECKPOINT = re.compile(r"step_(\d+)\.safetensors$")
KEEP_CHECKPOINTS = 2  # the latest, and the one before in case the latest cannot be read


def checkpoint_path(checkpoint_dir: str | Path, step: int) -> Path:
    return Path(checkpoint_dir) / f"step_{step:09d}.safetensors"


def checkpoints(checkpoint_dir: str | Path) -> list[tuple[int, Path]]:
    """(step, path) of the checkpoints in `checkpoint_dir`, the latest first."""
    paths = Path(checkpoint_dir).glob("step_*.safetensors")
    return sorted(((int(m.group(1)), p) for p in paths if (m := _CHECKPOINT.search(p.name))), reverse=True)


def latest_checkpoint(checkpoint_dir: str | Path) -> Path | None:
    found = checkpoints(checkpoint_dir)
    return found[0][1] if found else None


def load_state(learner: Learner, data: Mapping[str, np.ndarray], seed: int, path: str | Path):
    """The learner's train state in the checkpoint at `path`, of a run of `seed` on `data`
    (for looking inside a trained run: its critic, its value function)."""
    return checkpoint.load(path, _without_steps(_carry(learner, data, seed)))["learner"]


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = dataclasses.asdict(obj)
    return json.loads(json.dumps(obj, sort_keys=True, default=str))


def fingerprint(learner: Learner, data: Mapping[str, np.ndarray], seed: int, extra: Mapping | None = None) -> dict:
    """What must match for a checkpoint to be continued."""
    shapes = {k: list(np.shape(v)) for k, v in sorted(data.items())}
    return _jsonable({"learner": learner.name, "config": learner.config, "seed": seed, "data": shapes, **(extra or {})})


def _save(checkpoint_dir: Path, carry, step: int, history: History, run: dict) -> None:
    path = checkpoint_path(checkpoint_dir, step)
    checkpoint.save(path, carry, {"step": step, "run": run, "history": history})
    # Keep this one and the one before it; any later ones are of an abandoned past
    # (a resume that fell back from an unreadable checkpoint).
    older = [p for s, p in checkpoints(checkpoint_dir) if s < step]
    later = [p for s, p in checkpoints(checkpoint_dir) if s > step]
    for old in older[KEEP_CHECKPOINTS - 1 :] + later:
        old.unlink(missing_ok=True)


def _readable_metadata(path: Path) -> dict | None:
    try:
        meta = checkpoint.read_metadata(path)
        int(meta["step"]), list(meta["history"])
        return meta
    except Exception as err:  # a truncated or corrupt file: safetensors, JSON or a missing key
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        warnings.warn(f"{path}: unreadable checkpoint skipped ({reason})", stacklevel=4)
        return None


def _resume(checkpoint_dirs: Mapping[int, Path], carries: dict[int, dict], steps: int, runs: Mapping[int, dict]):
    """(loop states, step, histories) at the latest step every seed has a readable checkpoint of."""
    found: dict[int, dict[int, tuple[Path, dict]]] = {}
    for seed, directory in checkpoint_dirs.items():
        found[seed] = {}
        for _, path in checkpoints(directory):
            meta = _readable_metadata(path)
            if meta is None:
                continue
            if meta.get("run") != runs[seed]:
                raise ValueError(
                    f"{path}: written by another run ({meta.get('run')}); expected {runs[seed]}. "
                    "Use another output folder, or delete its checkpoints to start over."
                )
            if meta["step"] > steps:
                raise ValueError(f"{path}: already trained {meta['step']} steps, more than the {steps} asked for")
            found[seed][int(meta["step"])] = (path, meta)
    while True:
        common = set.intersection(*(set(f) for f in found.values()))
        if not common:
            if any(found.values()):
                message = f"no checkpoint step every seed of {sorted(found)} can resume from: starting over"
                warnings.warn(message, stacklevel=3)
            return carries, 0, {seed: [] for seed in carries}
        at = max(common)
        restored = {}
        for seed in carries:
            try:
                restored[seed] = checkpoint.load(found[seed][at][0], carries[seed])
            except ValueError as err:  # readable metadata, unreadable arrays
                warnings.warn(f"{str(err).splitlines()[0]}: checkpoint skipped", stacklevel=3)
                del found[seed][at]
                break
        else:
            newer = sorted({s for f in found.values() for s in f if s > at})
            if newer:
                message = f"seeds {sorted(carries)} resume from step {at}, the latest they all have (not {newer[-1]})"
                warnings.warn(message, stacklevel=3)
            return restored, at, {seed: list(found[seed][at][1]["history"]) for seed in carries}


# ---------------------------------------------------------------- the loop


def _check_every(name: str, every: int | None, log_every: int) -> None:
    if every is not None and (every <= 0 or every % log_every):
        raise ValueError(f"{name}={every} must be a positive multiple of log_every={log_every}")


def _check_finite(
    learner: Learner, seeds: Sequence[int], metrics: Mapping[str, np.ndarray], finite: np.ndarray, first: int, last: int
) -> None:
    for i, seed in enumerate(seeds):
        bad = sorted(k for k, v in metrics.items() if not np.isfinite(v[i])) + ([] if finite[i] else ["train state"])
        if bad:
            raise TrainingDiverged(
                f"{learner.name} seed {seed} diverged: non-finite {', '.join(bad)} in updates {first}..{last}; "
                "nothing of them was saved (lower the learning rates, or check the rewards' scale)"
            )


def train_stack(
    learner: Learner,
    data: Mapping[str, np.ndarray],
    steps: int,
    *,
    seeds: Sequence[int] = (0,),
    log_every: int = 1000,
    on_log: Callable[[dict], None] | None = None,
    checkpoint_dirs: Mapping[int, str | Path] | None = None,
    checkpoint_every: int | None = None,
    eval_fn: EvalFn | None = None,
    eval_every: int | None = None,
    run_info: Mapping | None = None,
    fused: bool | None = None,
) -> StackRun:
    """Train `learner` on `data` for `steps` updates, every seed of `seeds` in one stack.

    A seed's history has one record
    per chunk of `log_every` updates (the last chunk may be shorter):
    `{"step": ..., <mean of each metric over the chunk>, "time/updates_per_s",
    "time/elapsed_s" (since step 0, resumed stretches included)}` plus
    whatever `eval_fn(seed, state, step)` returns at every `eval_every` steps and at
    the end.  `on_log` gets, after every chunk, `{"step", "time/updates_per_s" (each
    seed's), "seeds": {seed: its new history record}}`.

    With `checkpoint_dirs` ({seed: folder}) every seed's state is saved every
    `checkpoint_every` steps and at the end, and a run whose fingerprints (learner,
    config, seed, data shapes, `run_info`) match continues from its checkpoints.

    `fused` runs each chunk as one jit call (a `lax.fori_loop` over its updates);
    `False` makes one jit call per update, batches still drawn inside jit and metrics
    summed on the device.  Both run the same updates; `None` picks `default_fused()`.
    """
    seeds = [int(s) for s in seeds]
    fused = default_fused() if fused is None else fused
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds {seeds} must be one or more distinct seeds")
    if steps <= 0 or log_every <= 0:
        raise ValueError(f"steps ({steps}) and log_every ({log_every}) must be > 0")
    _check_every("checkpoint_every", checkpoint_every, log_every)
    _check_every("eval_every", eval_every, log_every)
    if eval_every is not None and eval_fn is None:
        raise ValueError("eval_every needs an eval_fn")
    host = {k: np.asarray(v) for k, v in data.items()}
    carries = {seed: _carry(learner, host, seed) for seed in seeds}
    runs = {seed: fingerprint(learner, host, seed, run_info) for seed in seeds}
    step, histories = 0, {seed: [] for seed in seeds}
    dirs = None
    if checkpoint_dirs is not None:
        dirs = {seed: Path(checkpoint_dirs[seed]) for seed in seeds}
        for directory in dirs.values():
            directory.mkdir(parents=True, exist_ok=True)
        carries, step, histories = _resume(dirs, carries, steps, runs)
    resumed_at, rates = step, []
    # The time of the stretches before a resume, from the history the checkpoints carry
    # (none in checkpoints written before the history recorded it).
    before = histories[seeds[0]][-1].get(ELAPSED, 0.0) if histories[seeds[0]] else 0.0
    t_start = time.perf_counter()
    stack, device = place(stack_seeds([carries[seed] for seed in seeds]), host)

    def due(every: int | None) -> bool:
        return every is not None and (step % every == 0 or step == steps)

    while step < steps:
        n = min(log_every, steps - step)
        t0 = time.perf_counter()
        stack, metrics, finite = run_chunk(stack, device, n, learner, fused)  # waits for the chunk
        elapsed = time.perf_counter() - t0
        rates.append(n / elapsed)
        _check_finite(learner, seeds, metrics, finite, step + 1, step + n)
        step += n
        evaluate = eval_fn is not None and due(eval_every)
        stop = stopping.requested() and step < steps  # after this chunk's record, saved
        save = dirs is not None and (due(checkpoint_every) or step == steps or stop)
        # Copies, not views: the stack's buffers are donated to the next chunk.
        host_stack = jax.tree_util.tree_map(np.array, stack) if evaluate or save else None
        records = {}
        so_far = before + time.perf_counter() - t_start
        for i, seed in enumerate(seeds):
            record = {"step": step, **{k: float(v[i]) for k, v in metrics.items()}}
            record.update({"time/updates_per_s": n / elapsed, ELAPSED: so_far})
            if evaluate:
                record.update({k: float(v) for k, v in eval_fn(seed, seed_of(host_stack, i)["learner"], step).items()})
            histories[seed].append(record)
            records[seed] = record
            if save:
                _save(dirs[seed], seed_of(host_stack, i), step, histories[seed], runs[seed])
        if on_log is not None:
            on_log({"step": step, "time/updates_per_s": n / elapsed, "seeds": records})
        if stop:
            saved = "; checkpoints saved, the same call continues from them" if dirs is not None else ""
            stopping.check(f"{learner.name} seeds {','.join(map(str, seeds))} at step {step:,} of {steps:,}{saved}")
    final = jax.tree_util.tree_map(np.array, stack)
    states = {seed: seed_of(final, i)["learner"] for i, seed in enumerate(seeds)}
    return StackRun(states, histories, resumed_at, rates, before + time.perf_counter() - t_start)


def train_offline(
    learner: Learner,
    data: Mapping[str, np.ndarray],
    steps: int,
    *,
    seed: int = 0,
    checkpoint_dir: str | Path | None = None,
    eval_fn: Callable[[Any, int], Mapping[str, float]] | None = None,
    **kwargs,
) -> tuple[Any, History]:
    """`train_stack` for one seed: (its final train state, its history).

    `checkpoint_dir` is the seed's checkpoint folder and `eval_fn(state, step)` its
    evaluation; the other arguments are `train_stack`'s.
    """
    run = train_stack(
        learner,
        data,
        steps,
        seeds=[seed],
        checkpoint_dirs=None if checkpoint_dir is None else {seed: checkpoint_dir},
        eval_fn=None if eval_fn is None else (lambda _seed, state, step: eval_fn(state, step)),
        **kwargs,
    )
    return run.states[seed], run.histories[seed]


def start(
    learner: Learner, data: Mapping[str, np.ndarray], seeds: Sequence[int] = (0,), devices: Sequence | None = None
) -> tuple[dict, Batch]:
    """The fresh stack of `seeds` and the data on the device(s), as `train_stack` starts them."""
    host = {k: np.asarray(v) for k, v in data.items()}
    return place(stack_seeds([_carry(learner, host, seed) for seed in seeds]), host, devices)


def initial_state(learner: Learner, data: Mapping[str, np.ndarray], seed: int = 0) -> Any:
    """The train state `seed` starts from, as `train_stack` initialises it."""
    return _carry(learner, {k: np.asarray(v) for k, v in data.items()}, seed)["learner"]


def per_update_baseline(
    learner: Learner, data: Mapping[str, np.ndarray], steps: int, *, seed: int = 0
) -> tuple[Any, list[dict]]:
    """The updates `train_offline` runs (same seed, same batches), one jit call each.

    Returns the final learner state and every update's metrics.
    """
    stack, device = start(learner, data, [seed])
    infos = []
    for _ in range(steps):
        stack, info = _single(stack, device, learner=learner)
        infos.append(info)
    final = seed_of(jax.tree_util.tree_map(np.array, stack), 0)["learner"]
    return final, [{k: float(v[0]) for k, v in i.items()} for i in jax.device_get(infos)]
