"""Train an offline learner on a dataset folder, for one seed or several, into run folders.

A run folder (one per seed) holds, each written atomically:

- `policy.safetensors`: the actor's parameters, with metadata saying how to rebuild
  it (`kind`, dims, hidden sizes, observation normalisation) and where it came from
  (algo, config, steps, seed, dataset path and the sha256 of its `dataset.json`);
- `history.jsonl`: the mean losses of every `log_every` updates (and evaluations);
- `run.json`: the summary `train` returns (config, steps, wall time, updates/s);
- `checkpoints/`: the two latest full train states; a second call into the same
  folder with the same arguments continues from the latest readable one.

`train_seeds` trains several seeds of one (algo, config, dataset) into
`out_dir/seed<S>/`, stacked in one compiled program where that is faster
(`otpipe.agents.loop.seed_groups`); `train` is the same for one seed, into
`out_dir` itself.  `load_policy` and `evaluate_run` read a run folder back.

Which datasets a learner reads follows its flags (`otpipe.agents.learner.Learner`):
a labelled dataset (IQL, TD3+BC), the expert demos as the dataset (BC), a dataset
ranked by its true returns (10% BC), or the unlabeled dataset plus `experts_dir`
(DemoDICE).  `training_data` says which for the flows.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from otpipe import checkpoint
from otpipe.agents.learner import Learner
from otpipe.agents.loop import (
    StackRun,
    checkpoints,
    default_fused,
    latest_checkpoint,
    load_state,
    seed_groups,
    split_unless,
    train_stack,
)

# check_labeller and training_data live in the registry; the flows import them from here.
from otpipe.agents.registry import LEARNERS, check_labeller, make_learner, training_data  # noqa: F401
from otpipe.data.schema import META_FILE, read_dataset
from otpipe.devices import release_compiled_programs
from otpipe.evaluation import EvalResult, default_eval_episodes, evaluate
from otpipe.io import file_sha256, write_text_atomic
from otpipe.nn.numpy_policy import NumpyPolicy, load_actor

POLICY_FILE = "policy.safetensors"
HISTORY_FILE = "history.jsonl"
RUN_FILE = "run.json"
CHECKPOINT_DIR = "checkpoints"
SCORE = "eval/normalized_score"


def seed_dir(out_dir: str | Path, seed: int) -> Path:
    """The run folder of `seed` under a `train_seeds` output folder."""
    return Path(out_dir) / f"seed{seed}"


def _dataset_record(dataset) -> dict:
    return {
        "path": str(Path(dataset.path).resolve()),
        "name": dataset.meta.name,
        "dataset_json_sha256": file_sha256(Path(dataset.path) / META_FILE),
    }


def _policy_metadata(learner: Learner, dataset, experts, state, steps: int, seed: int) -> dict:
    norm = learner.obs_normalisation(state)
    return {
        "kind": learner.policy_kind,
        "env_id": dataset.meta.env_id,
        "obs_dim": dataset.meta.obs_dim,
        "act_dim": dataset.meta.act_dim,
        "hidden": list(learner.config.hidden),
        "obs_mean": None if norm is None else np.asarray(norm[0], np.float64).tolist(),
        "obs_std": None if norm is None else np.asarray(norm[1], np.float64).tolist(),
        "algo": learner.name,
        "config": json.loads(json.dumps(dataclasses.asdict(learner.config))),
        "steps": steps,
        "seed": seed,
        "dataset": _dataset_record(dataset),
        "experts": None if experts is None else _dataset_record(experts),
    }


def _last_eval(history: list[dict]) -> dict | None:
    last = next((r for r in reversed(history) if SCORE in r), None)
    return None if last is None else {k: v for k, v in last.items() if k.startswith("eval/") or k == "step"}


def _write_run(
    run_dir: Path, learner: Learner, dataset, experts, result: StackRun, seed: int, steps: int, info: dict
) -> dict:
    """The seed's policy, history and summary, written into its run folder."""
    state, history = result.states[seed], result.histories[seed]
    meta = _policy_metadata(learner, dataset, experts, state, steps, seed)
    checkpoint.save(run_dir / POLICY_FILE, state.actor, meta)
    write_text_atomic(run_dir / HISTORY_FILE, "".join(json.dumps(r) + "\n" for r in history))
    updates = steps - result.resumed_at
    rates = result.chunk_rates
    summary = {
        "algo": learner.name,
        "config": meta["config"],
        "steps": steps,
        "seed": seed,
        "dataset": meta["dataset"],
        "experts": meta["experts"],
        "env_id": dataset.meta.env_id,
        "resumed_at": result.resumed_at,
        "updates_this_run": updates,
        **info,  # wall and training time, stacking and fusing
        "updates_per_s": updates / info["train_s_this_run"] if updates else None,
        # Without the first chunk, which includes compilation.
        "steady_updates_per_s": float(np.median(rates[1:])) if len(rates) > 1 else None,
        "final": history[-1] if history else None,
        "evaluation": _last_eval(history),
        "policy": str(run_dir / POLICY_FILE),
    }
    write_text_atomic(run_dir / RUN_FILE, json.dumps(summary, indent=2) + "\n")
    return summary


def _resumable(groups: list[list[int]], checkpoint_dirs: Mapping[int, Path]) -> list[list[int]]:
    """`groups`, but a group whose seeds' latest checkpoints are at different steps split
    into single seeds.  A stack starts from a step all its seeds have, so seeds trained
    one at a time before (another version, `OTPIPE_STACKED=0`) and stopped would start
    over together; apart, each continues from its own checkpoint."""

    def latest(seed: int) -> int:
        found = checkpoints(checkpoint_dirs[seed])
        return found[0][0] if found else 0

    return split_unless(groups, lambda group: len({latest(seed) for seed in group}) == 1)


def _train_runs(
    dataset_dir: str | Path,
    run_dirs: Mapping[int, Path],
    *,
    algo: str,
    steps: int,
    experts_dir: str | Path | None,
    config: Mapping[str, Any] | Any | None,
    log_every: int,
    checkpoint_every: int | None,
    eval_every: int | None,
    eval_episodes: int,
    on_log: Callable[[dict], None] | None,
    stacked: bool | None,
    fused: bool | None,
) -> dict[int, dict]:
    """Train the seeds of `run_dirs` ({seed: run folder}); their summaries by seed."""
    t_start = time.perf_counter()
    seeds = list(run_dirs)
    learner = make_learner(algo, steps, config)
    dataset = read_dataset(dataset_dir)
    experts = read_dataset(experts_dir) if experts_dir is not None else None
    data = learner.prepare_data(dataset, experts)
    run_info = {"dataset_json_sha256": file_sha256(Path(dataset_dir) / META_FILE)}
    if experts is not None:
        run_info["experts_json_sha256"] = file_sha256(Path(experts_dir) / META_FILE)
    env_id = dataset.meta.env_id

    def eval_fn(seed: int, state, step: int) -> dict:
        result = evaluate(env_id, learner.policy(state), eval_episodes, seed=seed)
        return {
            "eval/mean_return": result.mean_return,
            "eval/std_return": result.std_return,
            SCORE: result.normalized_score,
        }

    scores: dict[int, float | None] = {seed: None for seed in seeds}

    def log(record: dict) -> None:
        for seed, seed_record in record["seeds"].items():
            scores[seed] = seed_record.get(SCORE, scores[seed])
        if on_log is not None:
            on_log({**record, "last_scores": dict(scores)})

    groups = seed_groups(learner, seeds) if stacked is None else [seeds] if stacked else [[s] for s in seeds]
    groups = _resumable(groups, {seed: run_dirs[seed] / CHECKPOINT_DIR for seed in seeds})
    fused = default_fused() if fused is None else fused
    summaries = {}
    for group in groups:
        t_train = time.perf_counter()
        result = train_stack(
            learner,
            data,
            steps,
            seeds=group,
            log_every=log_every,
            on_log=log,
            checkpoint_dirs={seed: run_dirs[seed] / CHECKPOINT_DIR for seed in group},
            checkpoint_every=checkpoint_every or 10 * log_every,
            eval_fn=eval_fn if eval_every is not None else None,
            eval_every=eval_every,
            run_info=run_info,
            fused=fused,
        )
        now = time.perf_counter()
        info = {
            "wall_s": now - t_start,
            "train_s": result.elapsed_s,  # a resumed training's whole time, not its last stretch
            "train_s_this_run": now - t_train,
            "stacked_with": group,
            "fused": fused,
        }
        for seed in group:
            summaries[seed] = _write_run(run_dirs[seed], learner, dataset, experts, result, seed, steps, info)
    release_compiled_programs()  # a process training run after run (a grid) keeps every program otherwise
    return summaries


def train_seeds(
    dataset_dir: str | Path,
    out_dir: str | Path,
    *,
    algo: str,
    steps: int,
    seeds: Sequence[int],
    config: Mapping[str, Any] | Any | None = None,
    experts_dir: str | Path | None = None,
    log_every: int = 1000,
    checkpoint_every: int | None = None,
    eval_every: int | None = None,
    eval_episodes: int = 5,
    on_log: Callable[[dict], None] | None = None,
    stacked: bool | None = None,
    fused: bool | None = None,
) -> dict[int, dict]:
    """Train `algo` on the dataset at `dataset_dir` for every seed of `seeds`, each into
    its run folder `out_dir/seed<S>/`; returns the run summaries by seed.

    The dataset is labelled for learners that need labels and the expert demos for BC;
    `experts_dir` is the expert demos for learners that read them besides (DemoDICE).
    `config` overrides the paper's defaults (a mapping, or a ready config).

    `stacked`: train the seeds together in one compiled program (`True`) or one after
    the other (`False`); `None` picks `otpipe.agents.loop.seed_groups`.  Either
    way every seed's run folder is the same format, and each seed's parameters are the
    same to float tolerance.  An interrupted call continues from the checkpoints, and
    a finished one trains nothing.  `checkpoint_every` defaults to `10 * log_every`.

    With `eval_every`, each seed's policy is rolled out `eval_episodes` times in the
    dataset's env every `eval_every` steps and at the end (`eval/*` entries in its
    history).  `on_log` gets after every chunk of `log_every` updates
    `{"step", "time/updates_per_s" (each seed's), "seeds": {seed: its history record},
    "last_scores": {seed: its latest eval/normalized_score or None}}`; one seed at a
    time, its records come seed after seed, each from its own step 1.  `fused`: see
    `otpipe.agents.loop.train_stack`.
    """
    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds {seeds} must be one or more distinct seeds")
    return _train_runs(
        dataset_dir,
        {seed: seed_dir(out_dir, seed) for seed in seeds},
        algo=algo,
        steps=steps,
        experts_dir=experts_dir,
        config=config,
        log_every=log_every,
        checkpoint_every=checkpoint_every,
        eval_every=eval_every,
        eval_episodes=eval_episodes,
        on_log=on_log,
        stacked=stacked,
        fused=fused,
    )


def train(
    dataset_dir: str | Path,
    out_dir: str | Path,
    *,
    algo: str = "iql",
    steps: int,
    experts_dir: str | Path | None = None,
    seed: int = 0,
    config: Mapping[str, Any] | Any | None = None,
    log_every: int = 1000,
    checkpoint_every: int | None = None,
    eval_every: int | None = None,
    eval_episodes: int = 5,
    on_log: Callable[[dict], None] | None = None,
    fused: bool | None = None,
) -> dict:
    """`train_seeds` for one seed, into `out_dir` itself; returns its run summary."""
    summaries = _train_runs(
        dataset_dir,
        {seed: Path(out_dir)},
        algo=algo,
        steps=steps,
        experts_dir=experts_dir,
        config=config,
        log_every=log_every,
        checkpoint_every=checkpoint_every,
        eval_every=eval_every,
        eval_episodes=eval_episodes,
        on_log=on_log,
        stacked=True,
        fused=fused,
    )
    return summaries[seed]


def _policy_path(run: str | Path) -> Path:
    run = Path(run)
    path = run / POLICY_FILE if run.is_dir() else run
    if not path.is_file():
        raise FileNotFoundError(f"{run}: no {POLICY_FILE} (not a finished training run)")
    return path


def load_policy(run: str | Path) -> NumpyPolicy:
    """The deterministic policy of a run folder (or of a policy `.safetensors` file)."""
    return load_actor(_policy_path(run))


def load_trained(run: str | Path, algo: str, what: str) -> tuple[Learner, dict[str, np.ndarray], Any]:
    """A run folder's learner, its prepared training data (the dataset's, and the demos'
    where its record names them) and its train state at its last checkpoint: for looking
    inside a trained `algo` run (`benchmarks.iql_weights`, `benchmarks.demodice_weights`).
    Another learner's run, or one without a checkpoint, is a ValueError naming the run
    (`what`: how the error names the expected learner)."""
    run = Path(run)
    record = json.loads((run / RUN_FILE).read_text())
    if record.get("algo") != algo:
        raise ValueError(f"{run}: an {record.get('algo')!r} run, not {what}")
    path = latest_checkpoint(run / "checkpoints")
    if path is None:
        raise ValueError(f"{run}: no checkpoint in {run / 'checkpoints'}")
    learner = make_learner(algo, record["steps"], record["config"])
    experts = record.get("experts")
    data = learner.prepare_data(read_dataset(record["dataset"]["path"]), experts and read_dataset(experts["path"]))
    return learner, data, load_state(learner, data, record["seed"], path)


def evaluate_run(run: str | Path, episodes: int | None = None, seed: int = 0, sampled: bool = False) -> EvalResult:
    """Roll the run's policy out in the env its dataset came from, on `episodes` episodes
    (default: its family's, 10 locomotion, 100 AntMaze).

    It acts by the policy's mean action, as the papers evaluate; `sampled` acts by a draw
    from its Gaussian instead (IQL, DemoDICE), the draws seeded by `seed`. A gait learnt
    from noisy data can need its noise: on the generated antmaze-umaze, IQL's policies
    reach the goal several times as often sampled as by their mean (docs/benchmarks.md)."""
    policy = load_policy(run)
    env_id = policy.metadata["env_id"]
    act = policy.mean_action
    if sampled:
        if policy.deterministic:
            raise ValueError(f"{run}: its policy ({policy.metadata.get('kind')}) is deterministic; nothing to sample")
        rng = np.random.default_rng(seed)
        act = functools.partial(policy.sample, rng=rng)
    return evaluate(env_id, act, default_eval_episodes(env_id) if episodes is None else episodes, seed)
