"""D4RL-style locomotion datasets rolled out from otpipe's shipped behaviour policies.

Follows D4RL: a 1000-step time limit, terminals (the MDP ended) kept apart from
timeouts (cut by the limit), actions sampled from the stochastic policy, and
medium-expert as a medium half followed by an expert half.  The last episode of a
level is usually cut by the transition budget; it is marked as a timeout since
nothing ended it.  AntMaze names (`antmaze-*`) go to `otpipe.antmaze.generate`.

medium-replay acts a SAC run out again from its shipped snapshots
(`otpipe.policies.training_replay`) through the same `collect` loop; its size is the
step the run's medium policy was taken at.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import numpy as np

from otpipe import policies, stopping
from otpipe.antmaze import generate as antmaze_generate
from otpipe.data.schema import Dataset, DatasetMeta, created_by, make_table, write_dataset
from otpipe.envs import env_info, make_env
from otpipe.io import check_target
from otpipe.policies.training_replay import ReplayBehaviour, load_record

LEVELS = ("random", "medium", "expert", "medium-expert", "medium-replay")
DEFAULT_TRANSITIONS = {"random": 1_000_000, "medium": 1_000_000, "expert": 1_000_000, "medium-expert": 2_000_000}


@dataclasses.dataclass(frozen=True)
class GeneratedName:
    family: str
    level: str

    @classmethod
    def parse(cls, name: str) -> "GeneratedName":
        family, _, level = name.partition("-")
        if family not in policies.FAMILIES or level not in LEVELS:
            choices = [f"{f}-{lv}" for f in policies.FAMILIES for lv in LEVELS]
            raise ValueError(f"unknown dataset {name!r}; choose one of {', '.join(choices)}")
        return cls(family, level)

    def __str__(self) -> str:
        return f"{self.family}-{self.level}"


def default_transitions(name: str, policy_dir: Path | None = None) -> int:
    """D4RL's size of the dataset `name` (what `make_dataset` makes without `transitions`);
    medium-replay: the step the run's medium policy was taken at."""
    if antmaze_generate.is_antmaze_name(name):
        return antmaze_generate.DEFAULT_TRANSITIONS
    spec = GeneratedName.parse(name)
    if spec.level == "medium-replay":
        return load_record(spec.family, policy_dir)["end_step"]
    return DEFAULT_TRANSITIONS[spec.level]


class Behaviour(Protocol):
    """Who acts in `collect`: an action per step (steps counted from 0, taken in order),
    the seed of each reset, and whether an episode is abandoned after a step."""

    def action(self, step: int, obs: np.ndarray) -> np.ndarray: ...

    def reset_seed(self, episode: int) -> int: ...  # episode: how many episodes ended before

    def cut_after(self, step: int) -> bool: ...


@dataclasses.dataclass
class IndependentBehaviour:
    """One fixed sampler and one generator for the whole rollout (random, medium, expert)."""

    sample_action: Callable[[np.ndarray, np.random.Generator], np.ndarray]
    seed: int

    def __post_init__(self):
        self.rng = np.random.default_rng(self.seed)

    def action(self, step: int, obs: np.ndarray) -> np.ndarray:
        return self.sample_action(obs, self.rng)

    def reset_seed(self, episode: int) -> int:
        return self.seed * 1_000_003 + episode

    def cut_after(self, step: int) -> bool:
        return False


def collect(
    env_id: str,
    behaviour: Behaviour,
    transitions: int,
    first_episode: int = 0,
    on_progress: Callable[[int], None] | None = None,
) -> dict[str, np.ndarray]:
    """Exactly `transitions` steps of `behaviour`; episode ids (and reset counts) start at `first_episode`."""
    env = make_env(env_id)
    info = env_info(env_id)
    obs_buf = np.empty((transitions, info.obs_dim), np.float32)
    next_buf = np.empty_like(obs_buf)
    act_buf = np.empty((transitions, info.act_dim), np.float32)
    rew_buf = np.empty(transitions, np.float32)
    term_buf = np.zeros(transitions, bool)
    time_buf = np.zeros(transitions, bool)
    ep_buf = np.empty(transitions, np.int64)
    step_buf = np.empty(transitions, np.int32)
    # A cut episode is a new episode of the data but restarts the same reset seed, as
    # the resumed SAC run restarted it: so ids and ended episodes are counted apart.
    episode, ended, t = first_episode, first_episode, 0
    obs, _ = env.reset(seed=behaviour.reset_seed(ended))
    for i in range(transitions):
        action = np.clip(behaviour.action(i, obs), -1.0, 1.0).astype(np.float32)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        obs_buf[i], act_buf[i], rew_buf[i], next_buf[i] = obs, action, reward, next_obs
        ep_buf[i], step_buf[i] = episode, t
        term_buf[i] = terminated
        cut = behaviour.cut_after(i)
        time_buf[i] = (truncated or cut) and not terminated
        t += 1
        obs = next_obs
        if terminated or truncated or cut:
            ended += terminated or truncated
            episode, t = episode + 1, 0
            obs, _ = env.reset(seed=behaviour.reset_seed(ended))
        if (i + 1) % 1000 == 0:
            stopping.check(f"generating {env_id}, {i + 1:,} of {transitions:,} transitions (nothing written)")
            if on_progress:
                on_progress(1000)
    if not (term_buf[-1] or time_buf[-1]):
        time_buf[-1] = True  # cut by the budget: bootstrapping is still allowed
    if on_progress:
        on_progress(transitions % 1000)
    env.close()
    return {
        "episode_id": ep_buf,
        "step": step_buf,
        "observation": obs_buf,
        "action": act_buf,
        "reward": rew_buf,
        "terminal": term_buf,
        "timeout": time_buf,
        "next_observation": next_buf,
    }


def _behaviour(family: str, level: str, policy_dir: Path | None, seed: int) -> Behaviour:
    if level == "medium-replay":
        # seed 0 is the run's own noise and episode seeds; others are other samples of it.
        return ReplayBehaviour.load(family, policy_dir, stream=seed)
    if level == "random":
        act_dim = env_info(family).act_dim
        return IndependentBehaviour(lambda obs, rng: rng.uniform(-1.0, 1.0, act_dim), seed)
    return IndependentBehaviour(policies.load(f"{family}-{level}", policy_dir).sample, seed)


def make_dataset(
    name: str,
    out: str | Path,
    *,
    transitions: int | None = None,
    seed: int = 0,
    policy_dir: Path | None = None,
    overwrite: bool = False,
    episodes_per_shard: int = 100,
    on_progress: Callable[[int], None] | None = None,
) -> Dataset:
    """Generate the dataset `name` (e.g. `hopper-medium-expert`) into the folder `out`."""
    if antmaze_generate.is_antmaze_name(name):
        return antmaze_generate.make_antmaze_dataset(
            name,
            out,
            transitions=transitions,
            seed=seed,
            policy_dir=policy_dir,
            overwrite=overwrite,
            episodes_per_shard=episodes_per_shard,
            on_progress=on_progress,
        )
    spec = GeneratedName.parse(name)
    check_target(out, overwrite)  # fail before minutes of rollouts, not after
    info = env_info(spec.family)
    total = default_transitions(name, policy_dir) if transitions is None else int(transitions)
    if total < 1:
        raise ValueError(f"transitions must be positive, got {total}")
    parts = (
        [("medium", total // 2), ("expert", total - total // 2)]
        if spec.level == "medium-expert"
        else [(spec.level, total)]
    )
    columns, next_episode, provenance = [], 0, {}
    for index, (level, n) in enumerate(parts):
        behaviour = _behaviour(spec.family, level, policy_dir, seed + 7919 * index)
        if isinstance(behaviour, ReplayBehaviour):
            if n > behaviour.record["end_step"]:
                raise ValueError(f"{spec} holds {behaviour.record['end_step']:,} transitions (the run's), not {n:,}")
            provenance["replay"] = behaviour.provenance()
        cols = collect(info.env_id, behaviour, n, next_episode, on_progress)
        next_episode = int(cols["episode_id"][-1]) + 1
        columns.append(cols)
    merged = {k: np.concatenate([c[k] for c in columns]) for k in columns[0]}
    config = {"name": str(spec), "transitions": total, "seed": seed}
    sources = {
        lv: policies.training_record(f"{spec.family}-{lv}", policy_dir).get("sha256")
        for lv, _ in parts
        if lv not in ("random", "medium-replay")
    }
    meta = DatasetMeta(
        name=str(spec),
        env_id=info.env_id,
        obs_dim=info.obs_dim,
        act_dim=info.act_dim,
        ref_min_score=info.ref_min_score,
        ref_max_score=info.ref_max_score,
        source={"kind": "generated", "policies": sources, "seed": seed, **provenance},
        created_by=created_by(config),
    )
    return write_dataset(out, make_table(**merged), meta, overwrite=overwrite, episodes_per_shard=episodes_per_shard)
