"""What the tests share: tiny data, files in the formats otpipe reads, servers and processes,
OT test clouds with their float64 references, tiny learners.  Tests import from here,
never from each other; fixtures are in the conftest files."""

from __future__ import annotations

import contextlib
import email.utils
import hashlib
import http.server
import json
import os
import re
import signal
import socket
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path

import gymnasium as gym
import h5py
import jax
import numpy as np
import pyarrow.parquet as pq
import pytest

from benchmarks.exact_ot import cost64, exp_rewards64, plan64
from otpipe import checkpoint
from otpipe.agents.iql import IQLConfig
from otpipe.agents.learner import Learner
from otpipe.data.episodes import episode_ends, ids_and_steps
from otpipe.data.schema import make_table
from otpipe.envs import env_info
from otpipe.nn.networks import GaussianPolicy, policy_network

# ---------------------------------------------------------------- transitions and log files


class ToyEnv(gym.Env):
    """`Toy-v0`: a registered env of 3-d observations and 2-d actions for data tests
    (otpipe refuses data of env ids gymnasium does not know)."""

    observation_space = gym.spaces.Box(-10.0, 10.0, (3,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(3, np.float32), {}

    def step(self, action):
        return np.zeros(3, np.float32), 0.0, False, False, {}


def random_transitions(lengths, obs_dim=3, act_dim=2, seed=0, rewards=True, terminal_last=None):
    """Column arrays for episodes of the given lengths (continuous within an episode)."""
    rng = np.random.default_rng(seed)
    cols = {k: [] for k in ("observation", "action", "reward", "terminal", "timeout", "next_observation")}
    for i, T in enumerate(lengths):
        states = rng.normal(size=(T + 1, obs_dim)).astype(np.float32)
        cols["observation"].append(states[:-1])
        cols["next_observation"].append(states[1:])
        cols["action"].append(rng.uniform(-1, 1, (T, act_dim)).astype(np.float32))
        cols["reward"].append(rng.normal(size=T).astype(np.float32))
        term = np.zeros(T, bool)
        timeout = np.zeros(T, bool)
        if terminal_last is None or terminal_last[i]:
            term[-1] = True
        else:
            timeout[-1] = True
        cols["terminal"].append(term)
        cols["timeout"].append(timeout)
    out = {k: np.concatenate(v) for k, v in cols.items()}
    ends = episode_ends(out["observation"], out["next_observation"], out["terminal"], out["timeout"])
    out["episode_id"], out["step"] = ids_and_steps(ends)
    if not rewards:
        out["reward"] = None
    return out


if "Toy-v0" not in gym.registry:
    gym.register("Toy-v0", entry_point=ToyEnv, max_episode_steps=100)


def write_log(
    path,
    lengths,
    *,
    first_id=0,
    obs_dim=3,
    act_dim=2,
    seed=0,
    rewards=True,
    env_id=None,
    drop=(),
    corrupt=None,
    extra=None,
):
    """One log file in the contract; returns the table written (before corruption)."""
    cols = random_transitions(lengths, obs_dim=obs_dim, act_dim=act_dim, seed=seed, rewards=rewards)
    cols["episode_id"] = cols["episode_id"] + first_id
    if corrupt:
        corrupt(cols)
    table = make_table(**cols, extra=extra)
    written = table.drop_columns(list(drop))
    if env_id:
        written = written.replace_schema_metadata({"otpipe.env_id": env_id})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(written, path)
    return table


# ---------------------------------------------------------------- D4RL files


OBS_DIM, ACT_DIM = 11, 3  # Hopper's


# (length, how the episode ends): 'terminal', 'timeout', 'jump' (no flag, the next
# row does not continue it) or 'none' (the file just stops).
EPISODES = [(5, "terminal"), (7, "timeout"), (4, "jump"), (6, "none")]


def d4rl_arrays(episodes=EPISODES, seed=0):
    rng = np.random.default_rng(seed)
    cols = {k: [] for k in ("observations", "next_observations", "actions", "rewards", "terminals", "timeouts")}
    for length, end in episodes:
        states = rng.normal(size=(length + 1, OBS_DIM)).astype(np.float32)
        cols["observations"].append(states[:-1])
        cols["next_observations"].append(states[1:])
        cols["actions"].append(rng.uniform(-1, 1, (length, ACT_DIM)).astype(np.float32))
        cols["rewards"].append(rng.normal(size=length).astype(np.float32))
        cols["terminals"].append(np.arange(length) == length - 1 if end == "terminal" else np.zeros(length, bool))
        cols["timeouts"].append(np.arange(length) == length - 1 if end == "timeout" else np.zeros(length, bool))
    return {k: np.concatenate(v) for k, v in cols.items()}


def antmaze_arrays(episodes, seed=0):
    """D4RL AntMaze-like arrays (29-d states, 8-d actions, `infos/goal`), without `next_observations`
    as in D4RL's files.  Each episode is (rows, end, goal_rows): the torso walks in small steps
    from a start 10 away from the previous episode's; `end` is "timeout" (its last row flagged),
    "reset" (the next episode starts with no flag, v0's fault) or "none" (the file stops);
    rewards and terminals are 1 at `goal_rows`, and the episode goes on after them."""
    rng = np.random.default_rng(seed)
    cols = {k: [] for k in ("observations", "actions", "rewards", "terminals", "timeouts", "infos/goal")}
    for index, (length, end, goal_rows) in enumerate(episodes):
        xy = np.array([10.0 * index, 0.0]) + np.cumsum(rng.uniform(-0.1, 0.1, (length, 2)), axis=0)
        cols["observations"].append(np.concatenate([xy, rng.normal(size=(length, 27))], axis=1).astype(np.float32))
        cols["actions"].append(rng.uniform(-1, 1, (length, 8)).astype(np.float32))
        reached = np.isin(np.arange(length), goal_rows)
        cols["rewards"].append(reached.astype(np.float32))
        cols["terminals"].append(reached)
        cols["timeouts"].append((np.arange(length) == length - 1) & (end == "timeout"))
        cols["infos/goal"].append(np.tile(rng.uniform(0, 20, 2), (length, 1)).astype(np.float32))
    return {k: np.concatenate(v) for k, v in cols.items()}


def write_hdf5(path: Path, arrays: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        for key, value in arrays.items():
            # D4RL stores the flags as bool and everything else as float32
            f.create_dataset(key, data=value)
        f.create_dataset("infos/qpos", data=np.zeros((len(arrays["observations"]), 6), np.float32))
        f.create_dataset("metadata/algorithm", data="SAC")
    return path


# ---------------------------------------------------------------- an HTTP server with byte ranges and validators


class RangeServer(http.server.ThreadingHTTPServer):
    """Serves `files` by name, honouring `Range: bytes=N-` and `If-Range` like a real server.

    Each file gets a strong `ETag` (a hash of its bytes) and a `Last-Modified` that
    changes whenever the file does; `validators` picks which of the two are sent.
    `cut_after` sends only that many body bytes of the next response and then closes
    the connection (a one-shot interruption); `ignore_range` answers 200 with the
    whole file as servers without range support do; `ignore_if_range` resumes
    without looking at If-Range, as broken servers do.  `requests` records each
    request's path, `range` and `if_range` headers.
    """

    daemon_threads = True

    def __init__(self):
        super().__init__(("127.0.0.1", 0), RangeHandler)
        self.modified: dict[str, str] = {}
        self.files = _Files(self)
        self.requests: list[dict] = []
        self.cut_after: int | None = None
        self.ignore_range = False
        self.ignore_if_range = False
        self.validators = {"etag", "last-modified"}
        self._clock = 1_700_000_000

    def url(self, name: str) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/{name}"

    def etag(self, name: str) -> str:
        return '"' + hashlib.sha256(self.files[name]).hexdigest()[:16] + '"'


class _Files(dict):
    """`server.files[name] = data`, stamping a new Last-Modified on every change."""

    def __init__(self, server: RangeServer):
        super().__init__()
        self.server = server

    def __setitem__(self, name: str, data: bytes) -> None:
        server = self.server
        server._clock += 60
        server.modified[name] = email.utils.formatdate(server._clock, usegmt=True)
        super().__setitem__(name, data)


class RangeHandler(http.server.BaseHTTPRequestHandler):
    def log_message(self, *args):  # keep test output quiet
        pass

    def do_GET(self):
        srv: RangeServer = self.server
        name = self.path.lstrip("/")
        wanted, if_range = self.headers.get("Range"), self.headers.get("If-Range")
        srv.requests.append({"path": self.path, "range": wanted, "if_range": if_range})
        body = srv.files.get(name)
        if body is None:
            self.send_error(404)
            return
        if wanted and if_range is not None and not srv.ignore_if_range:
            if if_range not in (srv.etag(name), srv.modified[name]):
                wanted = None  # RFC 9110: a failed If-Range means the whole file, 200
        start = 0
        if wanted and not srv.ignore_range:
            start = int(re.fullmatch(r"bytes=(\d+)-", wanted)[1])
            if start >= len(body):
                self.send_response(416)
                self.send_header("Content-Range", f"bytes */{len(body)}")
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
        else:
            self.send_response(200)
        if "etag" in srv.validators:
            self.send_header("ETag", srv.etag(name))
        if "last-modified" in srv.validators:
            self.send_header("Last-Modified", srv.modified[name])
        self.send_header("Content-Length", str(len(body) - start))
        self.end_headers()
        payload = body[start:]
        if srv.cut_after is not None:
            payload, srv.cut_after = payload[: srv.cut_after], None
        self.wfile.write(payload)


# ---------------------------------------------------------------- processes: servers and workers the tests start


REPO_ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def clean_env(**extra: str) -> dict[str, str]:
    """The environment without the caller's Prefect/MLflow/otpipe settings, plus `extra`."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_", "MLFLOW_", "OTPIPE_"))}
    env["PREFECT_SERVER_ANALYTICS_ENABLED"] = "false"
    return {**env, **extra}


def with_xla_flags(*flags: str) -> dict[str, str]:
    """This process's environment with `flags` added to its XLA_FLAGS, not replacing them."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = " ".join([env.get("XLA_FLAGS", ""), *flags]).strip()
    return env


def start(args: list[str], env: dict, log: Path) -> subprocess.Popen:
    """`args` in its own process group (so teardown reaches its children too)."""
    return subprocess.Popen(
        args, cwd=REPO_ROOT, env=env, stdout=open(log, "wb"), stderr=subprocess.STDOUT, start_new_session=True
    )


def stop(process: subprocess.Popen) -> None:
    """SIGTERM the process group (and any child that left it), then SIGKILL what is left."""
    import psutil  # a dependency of distributed, hence installed

    try:
        children = psutil.Process(process.pid).children(recursive=True)
    except psutil.NoSuchProcess:
        children = []
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGTERM)
    for child in children:
        with contextlib.suppress(psutil.NoSuchProcess):
            child.terminate()
    try:
        process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    _, alive = psutil.wait_procs(children, timeout=10)
    for child in alive:
        with contextlib.suppress(psutil.NoSuchProcess):
            child.kill()


def get_json(url: str) -> dict | None:
    try:
        with urllib.request.urlopen(url, timeout=5) as response:
            return json.loads(response.read())
    except (urllib.error.URLError, OSError, ValueError):
        return None


def wait_for(condition, timeout: float, process: subprocess.Popen, log: Path, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        if process.poll() is not None:
            pytest.fail(f"{what}: process exited with {process.returncode}\n{log.read_text()[-4000:]}")
        time.sleep(1)
    pytest.fail(f"{what}: not within {timeout:.0f}s\n{log.read_text()[-4000:]}")


# ---------------------------------------------------------------- policy files


def write_random_policy(policy_dir, name: str, seed: int = 0, hidden=(32, 32), env: str | None = None):
    """A random SAC actor saved as a shipped policy `name`, for the env `env` (default: the
    family the name starts with)."""
    info = env_info(env or name.split("-")[0])
    net = GaussianPolicy(info.act_dim, hidden, state_dependent_std=True)
    params = net.init(jax.random.PRNGKey(seed), np.zeros((1, info.obs_dim), np.float32))["params"]
    meta = {
        "kind": "sac-tanh-gaussian",
        "env_id": info.env_id,
        "obs_dim": info.obs_dim,
        "act_dim": info.act_dim,
        "hidden": list(hidden),
        "seed": seed,
    }
    checkpoint.save(policy_dir / f"{name}.safetensors", params, meta)
    (policy_dir / f"{name}.json").write_text(json.dumps({"name": name, "sha256": f"fake-{seed}"}))
    return policy_dir / f"{name}.safetensors"


TINY_HIDDEN = [8, 8]


def actor_params(kind: str = "deterministic-tanh", env: str = "hopper", hidden=TINY_HIDDEN, seed: int = 0) -> dict:
    info = env_info(env)
    net = policy_network(kind, info.act_dim, hidden)
    params = net.init(jax.random.PRNGKey(seed), np.zeros((1, info.obs_dim), np.float32))["params"]
    return jax.tree_util.tree_map(np.array, params)  # writable copies, to be poisoned


def policy_metadata(kind: str = "deterministic-tanh", env: str = "hopper", hidden=TINY_HIDDEN, normalised=True) -> dict:
    info = env_info(env)
    meta = {"kind": kind, "env_id": info.env_id, "obs_dim": info.obs_dim, "act_dim": info.act_dim}
    meta["hidden"] = list(hidden)
    meta["obs_mean"] = [0.0] * info.obs_dim if normalised else None
    meta["obs_std"] = [1.0] * info.obs_dim if normalised else None
    return meta


def write_run(run_dir, params: dict | None = None, meta: dict | None = None, kind: str = "deterministic-tanh"):
    """A finished training run as `otpipe evaluate RUN` reads it: RUN/policy.safetensors."""
    run_dir.mkdir(parents=True, exist_ok=True)
    params = actor_params(kind) if params is None else params
    return checkpoint.save(run_dir / "policy.safetensors", params, policy_metadata(kind) if meta is None else meta)


# ---------------------------------------------------------------- OT test clouds and their float64 references


D = 5  # atom dimension of most tests: one dimension keeps the number of jit compilations small


EPS = 0.01


def walk(T, d=D, seed=0, scale=0.1, offset=None):
    """A trajectory-like cloud: a random walk around a random (or given) point."""
    rng = np.random.default_rng(seed)
    start = rng.normal(size=d) if offset is None else np.asarray(offset, np.float64)
    return (np.cumsum(rng.normal(size=(T, d)), 0) * scale + start).astype(np.float32)


def gaussian(T, d=D, seed=0):
    """An unstructured cloud: far slower for Sinkhorn at epsilon 0.01 than a trajectory."""
    return np.random.default_rng(seed).normal(size=(T, d)).astype(np.float32)


def reference_plan(C, iterations=None):
    """The float64 plan of uniform weights: after `iterations` Sinkhorn iterations from f = 0, or converged."""
    P, info = plan64(C, EPS, iterations=iterations)
    assert iterations is not None or info["converged"], f"the float64 reference did not converge: {info}"
    return P


def reference_step_cost(x, y, cost="cosine", iterations=None):
    """c_t = sum_j P_tj C_tj with the float64 plan (converged, or after `iterations` from f = 0)."""
    C = cost64(x, y, cost)
    return (reference_plan(C, iterations) * C).sum(1)


def reference_rewards(episode, experts, cost="cosine", alpha=5.0, beta=5.0, squashing="exp", iterations=None):
    """Rewards of the expert with the largest reward sum; also its index and all sums."""
    T, d = episode.shape
    per_expert = []
    for expert in experts:
        c = reference_step_cost(episode, expert, cost, iterations=iterations)
        per_expert.append(exp_rewards64(c, d, alpha, beta) if squashing == "exp" else alpha * -c)
    sums = np.array([r.sum() for r in per_expert])
    return per_expert[int(np.argmax(sums))], int(np.argmax(sums)), sums


def assert_close(rewards, reference, rtol=1e-3, what=""):
    assert rewards.dtype == np.float32 and rewards.shape == reference.shape
    worst = np.max(np.abs(rewards - reference) / np.abs(reference))
    assert worst < rtol, f"{what}: max relative reward error {worst:.2e}"


# ---------------------------------------------------------------- a tiny learner


# Shared with test_iql.py (same values, so the compiled loop is reused there).
TINY = dict(hidden=(32, 32), batch_size=32, max_steps=400, actor_lr=1e-3, critic_lr=1e-3, value_lr=1e-3)


N, OBS_DIM, ACT_DIM = 64, 11, 3


def tiny_learner() -> Learner:
    return IQLConfig(**TINY).create()


def random_data(seed=0, n=N) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "observation": rng.normal(size=(n, OBS_DIM)).astype(np.float32),
        "action": rng.uniform(-1, 1, (n, ACT_DIM)).astype(np.float32),
        "reward": rng.normal(size=n).astype(np.float32),
        "mask": (rng.uniform(size=n) > 0.1).astype(np.float32),
        "next_observation": rng.normal(size=(n, OBS_DIM)).astype(np.float32),
    }


def leaves(state) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(state)]


def losses(history):
    return [{k: v for k, v in r.items() if not k.startswith("time/")} for r in history]


# ---------------------------------------------------------------- AntMaze


def teleport_ant(env: gym.Env, xy) -> None:
    """Put the ant's torso at (x, y) at rest, as if it had walked there (MuJoCo's derived
    quantities recomputed, so the next step starts from there)."""
    import mujoco

    inner = env.unwrapped
    inner.data.qpos[:2] = xy
    inner.data.qvel[:] = 0.0
    mujoco.mj_forward(inner.model, inner.data)


# A pipeline config small enough for a flow test: IQL on OT labels and on true rewards, 30
# updates; `dataset` is the config's dataset mapping (YAML flow style).
TINY_PIPELINE = """
name: {name}
dataset: {dataset}
experts: {{top_k: 1}}
methods:
  - {{labeller: ot, learner: iql}}
  - {{labeller: "true", learner: iql}}
labellers:
  ot: {{epsilon: 0.01, max_iterations: 3000}}
learners:
  iql: {{hidden: [32, 32], batch_size: 32}}
steps: 30
episodes_per_shard: 20
evaluation: {{episodes: 1}}
"""
TINY_DATASET = "{make: hopper-random, transitions: 1200, seed: 0}"
