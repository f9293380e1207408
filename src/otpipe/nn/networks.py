"""The flax networks of every learner and of ORIL's discriminator: MLPs, twin critics,
Gaussian and deterministic policies, and the tanh-Gaussian log-densities.

Kept in one place so that a checkpoint written by one learner can be read by the
evaluation code without knowing which learner wrote it.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def default_init(scale: float = jnp.sqrt(2.0)):
    return nn.initializers.orthogonal(scale)


def kernel_initializer(kind: str, scale: float = jnp.sqrt(2.0)):
    """`orthogonal` (otpipe's, scaled by `scale`) or `he_normal` (Keras's truncated
    normal with variance 2 / fan_in, as DemoDICE's authors' code uses on every layer;
    `scale` does not apply to it)."""
    if kind == "orthogonal":
        return default_init(scale)
    if kind == "he_normal":
        return nn.initializers.he_normal()
    raise ValueError(f"unknown kernel initialiser {kind!r}: orthogonal or he_normal")


class MLP(nn.Module):
    hidden: Sequence[int]
    out_dim: int
    out_scale: float = 1.0
    dropout: float | None = None
    kernel_init: str = "orthogonal"
    out_bias: bool = True  # False: the last layer is linear without a bias

    @nn.compact
    def __call__(self, x, training: bool = False):
        for width in self.hidden:
            x = nn.relu(nn.Dense(width, kernel_init=kernel_initializer(self.kernel_init))(x))
            if self.dropout:
                x = nn.Dropout(self.dropout, deterministic=not training)(x)
        out_init = kernel_initializer(self.kernel_init, self.out_scale)
        return nn.Dense(self.out_dim, kernel_init=out_init, use_bias=self.out_bias)(x)


class Critic(nn.Module):
    """Q(s, a), or V(s) when called without an action."""

    hidden: Sequence[int] = (256, 256)
    kernel_init: str = "orthogonal"
    out_bias: bool = True

    @nn.compact
    def __call__(self, obs, action=None):
        x = obs if action is None else jnp.concatenate([obs, action], -1)
        return MLP(self.hidden, 1, kernel_init=self.kernel_init, out_bias=self.out_bias)(x)[..., 0]


class TwinCritic(nn.Module):
    """Two independent Q networks evaluated in one vmapped call."""

    hidden: Sequence[int] = (256, 256)

    @nn.compact
    def __call__(self, obs, action):
        twin = nn.vmap(
            Critic,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=0,
            axis_size=2,
        )
        return twin(self.hidden)(obs, action)


class GaussianPolicy(nn.Module):
    """Diagonal Gaussian over actions.

    `state_dependent_std=False` is IQL's policy (a learned log-std vector and a tanh
    on the mean); `True` with `squash=True` is SAC's tanh-Gaussian.  Either way the
    deterministic action is `mean_action`.
    """

    act_dim: int
    hidden: Sequence[int] = (256, 256)
    state_dependent_std: bool = True
    tanh_mean: bool = False
    kernel_init: str = "orthogonal"  # how training starts; a checkpoint reads the same either way

    @nn.compact
    def __call__(self, obs):
        out_dim = 2 * self.act_dim if self.state_dependent_std else self.act_dim
        out = MLP(self.hidden, out_dim, out_scale=1e-2, kernel_init=self.kernel_init)(obs)
        if self.state_dependent_std:
            mean, log_std = jnp.split(out, 2, -1)
        else:
            mean = out
            log_std = self.param("log_std", nn.initializers.zeros, (self.act_dim,))
            log_std = jnp.broadcast_to(log_std, mean.shape)
        if self.tanh_mean:
            mean = jnp.tanh(mean)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class DeterministicPolicy(nn.Module):
    """a = tanh(MLP(s)): the actor of TD3+BC and BC."""

    act_dim: int
    hidden: Sequence[int] = (256, 256)

    @nn.compact
    def __call__(self, obs):
        return jnp.tanh(MLP(self.hidden, self.act_dim)(obs))


def policy_network(kind: str, act_dim: int, hidden: Sequence[int]) -> nn.Module:
    """The actor network of a policy `kind` (`otpipe.nn.numpy_policy.POLICY_KINDS`)."""
    hidden = tuple(hidden)
    if kind == "gaussian-tanh-mean":
        return GaussianPolicy(act_dim, hidden, state_dependent_std=False, tanh_mean=True)
    if kind in ("tanh-gaussian", "sac-tanh-gaussian"):
        return GaussianPolicy(act_dim, hidden, state_dependent_std=True)
    if kind == "deterministic-tanh":
        return DeterministicPolicy(act_dim, hidden)
    raise ValueError(f"unknown policy kind {kind!r}")


def tanh_gaussian_log_prob(mean, log_std, action, eps: float = 1e-6):
    """log-density of `action` under tanh(N(mean, std)): the change of variables of
    `sample_tanh_gaussian`, at the pre-tanh point atanh(action) (clipped inside +-1)."""
    pre = jnp.arctanh(jnp.clip(action, -1.0 + eps, 1.0 - eps))
    return gaussian_log_prob(mean, log_std, pre) - _tanh_log_det(pre)


def gaussian_log_prob(mean, log_std, x):
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1)


def _tanh_log_det(pre):
    # log|d tanh/dx| written in the numerically stable softplus form.
    return jnp.sum(2.0 * (jnp.log(2.0) - pre - jax.nn.softplus(-2.0 * pre)), -1)


def sample_tanh_gaussian(key, mean, log_std):
    """Reparameterised sample of tanh(N(mean, std)) and its log-density."""
    pre = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    return jnp.tanh(pre), gaussian_log_prob(mean, log_std, pre) - _tanh_log_det(pre)
