"""A trained actor as a plain NumPy function: fast per-step inference for rollouts.

A jitted call per environment step costs ~350 us on this CPU (argument handling of
the parameter pytree); the same 256x256 MLP in NumPy costs a few tens of us, so
data generation and evaluation run the actor here.  Works for every actor in
`otpipe.nn.networks` (`POLICY_KINDS` lists them by the `kind` their checkpoints
carry): SAC's and DemoDICE's tanh-Gaussian, IQL's tanh-mean Gaussian and the
deterministic tanh actor of TD3+BC and BC.  `load_actor` reads any of them back from
a policy file (parameters plus the metadata that says how to rebuild them).
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Any

import numpy as np

from otpipe import checkpoint

# kind -> (squash, deterministic): what `NumpyPolicy` does with the network's outputs.
POLICY_KINDS = {
    "gaussian-tanh-mean": (False, False),  # IQL
    "sac-tanh-gaussian": (True, False),  # the online SAC behaviour policies
    "tanh-gaussian": (True, False),  # DemoDICE
    "deterministic-tanh": (False, True),  # TD3+BC, BC
}


@dataclasses.dataclass
class NumpyPolicy:
    layers: list[tuple[np.ndarray, np.ndarray]]
    log_std: np.ndarray | None  # state-independent log-std, or None if the net outputs it
    squash: bool  # tanh-Gaussian (SAC): tanh after sampling; else tanh on the mean (IQL)
    act_dim: int
    obs_mean: np.ndarray | None = None
    obs_std: np.ndarray | None = None
    metadata: dict = dataclasses.field(default_factory=dict)
    deterministic: bool = False  # the net outputs the pre-tanh action itself (no log-std)
    _layers64: list[tuple[np.ndarray, np.ndarray]] = dataclasses.field(init=False, repr=False, default_factory=list)

    def __post_init__(self):
        self._layers64 = [(np.asarray(w, np.float64), np.asarray(b, np.float64)) for w, b in self.layers]

    @classmethod
    def from_params(cls, params: dict, act_dim: int, squash: bool, **kwargs) -> "NumpyPolicy":
        mlp = params["MLP_0"]
        names = sorted(mlp, key=lambda n: int(n.split("_")[1]))
        layers = [(np.asarray(mlp[n]["kernel"], np.float32), np.asarray(mlp[n]["bias"], np.float32)) for n in names]
        log_std = np.asarray(params["log_std"], np.float32) if "log_std" in params else None
        return cls(layers, log_std, squash, act_dim, **kwargs)

    @classmethod
    def of_kind(cls, kind: str, params: dict, **kwargs) -> "NumpyPolicy":
        """The policy of a `POLICY_KINDS` actor; `act_dim` read off its output layer."""
        if kind not in POLICY_KINDS:
            raise ValueError(f"unknown policy kind {kind!r}; known: {sorted(POLICY_KINDS)}")
        squash, deterministic = POLICY_KINDS[kind]
        policy = cls.from_params(params, 0, squash, deterministic=deterministic, **kwargs)
        width = policy.layers[-1][1].shape[0]  # a state-dependent std doubles the outputs
        policy.act_dim = width if deterministic or policy.log_std is not None else width // 2
        return policy

    def mean_and_log_std(self, obs: np.ndarray):
        """The pre-squash mean and the clipped log std (None for a deterministic policy)."""
        # Float32 values throughout, but every sum and every tanh or exp is taken in float64
        # and rounded to float32. A float32 matmul's last bit follows its summation order,
        # which OpenBLAS picks with its kernel by the CPU (and a fresh-clone pytest run here
        # got another kernel's numbers than a script on the same machine); the float32
        # rounding of a float64 sum is the same for every order (barring a sum within 1e-16
        # of a rounding boundary), so a rollout replays whichever kernel runs it. Without
        # this the contacts amplified the last bit into a fall: a walker2d-medium episode's
        # return 3364 under one kernel, 1081 under another. Elementwise float32 arithmetic
        # is exactly rounded everywhere and needs nothing.
        x = np.asarray(obs, np.float32)
        if self.obs_mean is not None:
            x = (x - self.obs_mean) / self.obs_std
        for i, (w, b) in enumerate(self._layers64):
            x = (x.astype(np.float64) @ w + b).astype(np.float32)
            if i < len(self._layers64) - 1:
                np.maximum(x, 0.0, out=x)
        if self.deterministic:
            return x, None
        if self.log_std is None:
            mean, log_std = np.split(x, 2, axis=-1)
        else:
            mean, log_std = x, np.broadcast_to(self.log_std, x.shape)
        return mean, np.clip(log_std, -5.0, 2.0)

    def mean_action(self, obs: np.ndarray) -> np.ndarray:
        mean, _ = self.mean_and_log_std(obs)
        return _tanh(mean)

    def sample(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        mean, log_std = self.mean_and_log_std(obs)
        if log_std is None:  # a deterministic policy's sample is its action
            return _tanh(mean)
        noise = _exp(log_std) * rng.standard_normal(mean.shape, dtype=np.float32)
        if self.squash:
            return _tanh(mean + noise)
        return np.clip(_tanh(mean) + noise, -1, 1)

    __call__ = mean_action


def _tanh(x: np.ndarray) -> np.ndarray:
    """float32 tanh that every CPU computes alike: NumPy's float32 tanh and exp are
    vectorised per instruction set and may differ in the last bit (see `mean_and_log_std`)."""
    return np.tanh(x.astype(np.float64)).astype(np.float32)


def _exp(x: np.ndarray) -> np.ndarray:
    return np.exp(x.astype(np.float64)).astype(np.float32)


def load_actor(path: str | Path, kinds: tuple[str, ...] | None = None) -> NumpyPolicy:
    """The actor of a policy `.safetensors` file, with its metadata and observation
    standardisation; `kinds` limits which `POLICY_KINDS` are accepted."""
    meta = checkpoint.read_metadata(path)
    kind = meta.get("kind")
    if kind not in (kinds or POLICY_KINDS):
        raise ValueError(f"{path}: policy kind {kind!r} is not one of {sorted(kinds or POLICY_KINDS)}")
    params = checkpoint.load(path, _parameter_template(kind, meta["act_dim"], tuple(meta["hidden"]), meta["obs_dim"]))
    norm = {}
    if meta.get("obs_mean") is not None:
        norm = {key: np.asarray(meta[key], np.float32) for key in ("obs_mean", "obs_std")}
    return NumpyPolicy.of_kind(kind, params, metadata=meta, **norm)


@functools.cache
def _parameter_template(kind: str, act_dim: int, hidden: tuple[int, ...], obs_dim: int) -> Any:
    """The actor's parameter shapes, traced, not computed: initialising the network
    compiled dozens of small programs per file, and a medium-replay loads 50 snapshots."""
    import jax  # only where a parameter template is needed

    from otpipe.nn.networks import policy_network

    net = policy_network(kind, act_dim, hidden)
    return jax.eval_shape(net.init, jax.random.PRNGKey(0), np.zeros((1, obs_dim), np.float32))["params"]


def load_sac_actor(path: str | Path) -> NumpyPolicy:
    """Read an actor snapshot written by `otpipe.agents.online` (a shipped behaviour policy)."""
    return load_actor(path, kinds=("sac-tanh-gaussian",))
