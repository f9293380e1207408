"""Train an offline learner on a dataset folder and write a run folder.

A run folder holds, each written atomically:

- `policy.safetensors`: the actor's parameters, with metadata saying how to rebuild
  it (`kind`, dims, hidden sizes, observation normalisation) and where it came from
  (algo, config, steps, seed, dataset path and the sha256 of its `dataset.json`);
- `history.jsonl`: the mean losses of every `log_every` updates (and evaluations);
- `run.json`: the summary `train` returns (config, steps, wall time, updates/s);
- `checkpoints/`: the latest full train state; a second `train` into the same folder
  with the same arguments continues from it.

`load_policy` and `evaluate_run` read a run folder back.

Which datasets a learner reads follows its class flags (`otpipe.agents.loop.Learner`):
a labelled dataset (IQL, TD3+BC), the expert demos as the dataset (BC), a dataset
ranked by its true returns (10% BC), or the unlabeled dataset plus `experts_dir`
(DemoDICE).  `training_data` says which for the flows.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from otpipe import checkpoint
from otpipe.agents import bc, demodice, iql, td3bc
from otpipe.agents.loop import Learner, default_fused, latest_checkpoint, train_offline
from otpipe.agents.policy import POLICY_KINDS, NumpyPolicy
from otpipe.data.schema import META_FILE, read_dataset
from otpipe.evaluation import EvalResult, evaluate
from otpipe.io import file_sha256, write_text_atomic

LEARNERS: dict[str, type[Learner]] = {
    "iql": iql.IQL,
    "td3bc": td3bc.TD3BC,
    "bc": bc.BC,
    "bc10": bc.TopFractionBC,
    "demodice": demodice.DemoDICE,
}

POLICY_FILE = "policy.safetensors"
HISTORY_FILE = "history.jsonl"
RUN_FILE = "run.json"
CHECKPOINT_DIR = "checkpoints"


def make_learner(algo: str, steps: int, config: Mapping[str, Any] | Any | None = None) -> Learner:
    """The learner for `algo` with its paper defaults, `config` overriding some of them.

    `config` is a mapping of field overrides or a ready config dataclass.  A config
    with a `max_steps` field (a learning-rate schedule horizon) gets `steps` unless the
    overrides name it.
    """
    cls = learner_class(algo)
    if dataclasses.is_dataclass(config):
        return cls(config)
    overrides = dict(config or {})
    fields = {f.name for f in dataclasses.fields(cls.config_class)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown {algo} config keys {unknown}; known: {sorted(fields)}")
    if "max_steps" in fields and "max_steps" not in overrides:
        overrides["max_steps"] = max(int(steps), 1)
    # Lists (from YAML or JSON) become tuples: configs are hashable static jit arguments.
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    return cls(cls.config_class(**overrides))


def learner_class(algo: str) -> type[Learner]:
    if algo not in LEARNERS:
        raise ValueError(f"unknown algo {algo!r}; known: {sorted(LEARNERS)}")
    return LEARNERS[algo]


def check_labeller(algo: str, labelled: bool) -> None:
    """A learner that trains on reward labels needs a labeller; one that reads none gets none.

    `labelled`: whether the method has a labeller (not `labeller: none`).  Either
    mismatch would run silently on the wrong data (IQL on a source dataset's true
    rewards, or BC next to labels it never reads), so both are errors.
    """
    cls = learner_class(algo)
    if cls.needs_labels and not labelled:
        raise ValueError(f"learner {algo!r} trains on reward labels: give it a labeller (ot, true, ...), not 'none'")
    if labelled and not cls.needs_labels:
        raise ValueError(f"learner {algo!r} reads no reward labels: give it labeller 'none'")


def training_data(algo: str, dataset: Path, experts: Path) -> tuple[Path, Path | None]:
    """(the dataset `algo` trains on, the experts it also reads or None), given the
    pipeline's (labelled or source) dataset and its expert demos."""
    cls = learner_class(algo)
    return (experts if cls.trains_on_experts else dataset), (experts if cls.needs_experts else None)


def _dataset_record(dataset) -> dict:
    return {
        "path": str(Path(dataset.path).resolve()),
        "name": dataset.meta.name,
        "dataset_json_sha256": file_sha256(Path(dataset.path) / META_FILE),
    }


def _policy_metadata(learner: Learner, dataset, experts, data, steps: int, seed: int) -> dict:
    norm = learner.obs_normalisation(data)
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
    """Train `algo` on the dataset at `dataset_dir`; returns the run summary.

    The dataset is labelled for learners that need labels and the expert demos for BC;
    `experts_dir` is the expert demos for learners that read them besides (DemoDICE).

    `checkpoint_every` defaults to `10 * log_every`.  With `eval_every`, the policy is
    rolled out `eval_episodes` times in the dataset's env every `eval_every` steps and
    at the end (`eval/*` entries in the history).  `fused`: see
    `otpipe.agents.loop.train_offline` (`None` picks what is fastest on this backend).
    """
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    dataset = read_dataset(dataset_dir)
    learner = make_learner(algo, steps, config)
    if learner.needs_experts != (experts_dir is not None):
        need = "needs the expert demos (experts_dir)" if learner.needs_experts else "reads no expert demos besides its dataset"
        raise ValueError(f"{algo} {need}")
    experts = read_dataset(experts_dir) if experts_dir is not None else None
    data = learner.prepare_data(dataset, experts)
    dataset_hash = file_sha256(Path(dataset_dir) / META_FILE)
    run_info = {"dataset_json_sha256": dataset_hash}
    if experts is not None:
        run_info["experts_json_sha256"] = file_sha256(Path(experts_dir) / META_FILE)
    env_id = dataset.meta.env_id

    eval_fn = None
    if eval_every is not None:

        def eval_fn(state, step):
            result = evaluate(env_id, learner.policy(state, data), eval_episodes, seed=seed)
            return {
                "eval/mean_return": result.mean_return,
                "eval/std_return": result.std_return,
                "eval/normalized_score": result.normalized_score,
            }

    rates: list[float] = []

    def log(record: dict) -> None:
        rates.append(record["time/updates_per_s"])
        if on_log is not None:
            on_log(record)

    latest = latest_checkpoint(out_dir / CHECKPOINT_DIR)
    resumed_at = int(checkpoint.read_metadata(latest)["step"]) if latest else 0
    t_train = time.perf_counter()
    state, history = train_offline(
        learner,
        data,
        steps,
        seed=seed,
        log_every=log_every,
        on_log=log,
        checkpoint_dir=out_dir / CHECKPOINT_DIR,
        checkpoint_every=checkpoint_every or 10 * log_every,
        eval_fn=eval_fn,
        eval_every=eval_every,
        run_info=run_info,
        fused=fused,
    )
    train_s = time.perf_counter() - t_train

    meta = _policy_metadata(learner, dataset, experts, data, steps, seed)
    checkpoint.save(out_dir / POLICY_FILE, learner.actor_params(state), meta)
    write_text_atomic(out_dir / HISTORY_FILE, "".join(json.dumps(r) + "\n" for r in history))
    updates = steps - resumed_at
    last_eval = next((r for r in reversed(history) if "eval/mean_return" in r), None)
    summary = {
        "algo": learner.name,
        "config": meta["config"],
        "steps": steps,
        "seed": seed,
        "dataset": meta["dataset"],
        "experts": meta["experts"],
        "env_id": env_id,
        "resumed_at": resumed_at,
        "updates_this_run": updates,
        "wall_s": time.perf_counter() - t_start,
        "train_s": train_s,
        "updates_per_s": updates / train_s if updates else None,
        "fused": default_fused() if fused is None else fused,
        # Without the first chunk, which includes compilation.
        "steady_updates_per_s": float(np.median(rates[1:])) if len(rates) > 1 else None,
        "final": history[-1] if history else None,
        "evaluation": None if last_eval is None else {k: v for k, v in last_eval.items() if k.startswith("eval/") or k == "step"},
        "policy": str(out_dir / POLICY_FILE),
    }
    write_text_atomic(out_dir / RUN_FILE, json.dumps(summary, indent=2) + "\n")
    return summary


def _policy_path(run: str | Path) -> Path:
    run = Path(run)
    path = run / POLICY_FILE if run.is_dir() else run
    if not path.is_file():
        raise FileNotFoundError(f"{run}: no {POLICY_FILE} (not a finished training run)")
    return path


def load_policy(run: str | Path) -> NumpyPolicy:
    """The deterministic policy of a run folder (or of a policy `.safetensors` file)."""
    path = _policy_path(run)
    meta = checkpoint.read_metadata(path)
    kind = meta.get("kind")
    if kind == "sac-tanh-gaussian":
        from otpipe.agents.policy import load_sac_actor

        return load_sac_actor(path)
    if kind not in POLICY_KINDS:
        raise ValueError(f"{path}: unknown policy kind {kind!r}")
    import jax  # only where a parameter template is needed

    from otpipe.agents.networks import policy_network

    net = policy_network(kind, meta["act_dim"], meta["hidden"])
    template = net.init(jax.random.PRNGKey(0), np.zeros((1, meta["obs_dim"]), np.float32))["params"]
    params = checkpoint.load(path, template)
    norm = {}
    if meta.get("obs_mean") is not None:
        norm = {"obs_mean": np.asarray(meta["obs_mean"], np.float32), "obs_std": np.asarray(meta["obs_std"], np.float32)}
    return NumpyPolicy.of_kind(kind, params, metadata=meta, **norm)


def evaluate_run(run: str | Path, episodes: int = 10, seed: int = 0) -> EvalResult:
    """Roll the run's deterministic policy out in the env its dataset came from."""
    policy = load_policy(run)
    return evaluate(policy.metadata["env_id"], policy.mean_action, episodes, seed)
