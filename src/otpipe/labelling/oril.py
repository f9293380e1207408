"""ORIL (Zolna et al. 2020): a positive-unlabeled state discriminator as the reward.

`R(s) = sigmoid(MLP(s))` learns to tell the expert's states (positive) from the
dataset's (unlabeled, which holds expert-like states too) with the PU loss

    eta * BCE(R(e), 1) + [BCE(R(u), 0) - eta * BCE(R(e), 0)]

(eta = 0.5, the share of positives assumed among the unlabeled states).  The bracket,
the negative-class risk, can go below 0, i.e. overfit; `non_negative=True` clamps it
at 0 (the nnPU variant).  The reward of a transition is the probability `R(s_t)`.

The bracket is unbounded below: when the expert's states can be told from most of the
unlabeled ones (fewer expert-like states among them than `eta` claims), raising the
expert logits lowers it without end, the loss diverges and the labels become 0 or 1, a
classifier's verdict rather than a graded reward.  The report says so:
`max_final_loss` (the mean of the last 100 updates' losses) and `saturated_labels`
(the labels within 1e-3 of 0 or 1).

Training is one jitted `lax.scan` over `steps` Adam updates, each on `batch_size`
expert and `batch_size` unlabeled states drawn with replacement inside jit, so the
labels are a function of the data and `seed` alone.  The reference code trains the
discriminator alongside IQL (one update per IQL step, Adam 3e-4) and relabels every
batch with the current network; here it is trained first, for a fixed budget, and
the labels are fixed, which is what a labeller of a dataset can do.  Observations are
used raw, as published.

Unlike the per-episode labellers, the discriminator depends on all the unlabeled
states it is trained on: labelled shard by shard, each shard gets its own.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax

from otpipe.data.schema import Dataset
from otpipe.labelling.configs import ORILConfig
from otpipe.labelling.registry import Labels
from otpipe.nn.networks import MLP

APPLY_CHUNK = 1 << 16  # states per discriminator call when labelling
SATURATION = 1e-3  # a label this close to 0 or 1 counts as saturated in the report


def pu_loss(expert_logits: jax.Array, unlabeled_logits: jax.Array, eta: float, non_negative: bool = False) -> jax.Array:
    """ORIL's positive-unlabeled loss on logits.

    `softplus(-x) = BCE(sigmoid(x), 1)` and `softplus(x) = BCE(sigmoid(x), 0)`."""
    positive = eta * jnp.mean(jax.nn.softplus(-expert_logits))
    negative = jnp.mean(jax.nn.softplus(unlabeled_logits)) - eta * jnp.mean(jax.nn.softplus(expert_logits))
    return positive + (jnp.maximum(negative, 0.0) if non_negative else negative)


_STATIC = ("hidden", "eta", "non_negative", "learning_rate", "batch_size", "steps")


@partial(jax.jit, static_argnames=_STATIC)
def _train(expert_states, unlabeled_states, key, *, hidden, eta, non_negative, learning_rate, batch_size, steps):
    # The seed comes in as a traced key, so runs that differ only in seed share one compilation.
    net = MLP(hidden, 1)
    optimizer = optax.adam(learning_rate)
    k_init, k_steps = jax.random.split(key)
    params = net.init(k_init, expert_states[:1])

    def loss_fn(params, expert, unlabeled):
        return pu_loss(net.apply(params, expert)[:, 0], net.apply(params, unlabeled)[:, 0], eta, non_negative)

    def update(carry, key):
        params, opt_state = carry
        k_expert, k_unlabeled = jax.random.split(key)
        expert = expert_states[jax.random.randint(k_expert, (batch_size,), 0, expert_states.shape[0])]
        unlabeled = unlabeled_states[jax.random.randint(k_unlabeled, (batch_size,), 0, unlabeled_states.shape[0])]
        loss, grads = jax.value_and_grad(loss_fn)(params, expert, unlabeled)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), loss

    (params, _), losses = jax.lax.scan(update, (params, optimizer.init(params)), jax.random.split(k_steps, steps))
    return params, losses


@partial(jax.jit, static_argnames=("hidden",))
def _probabilities(params, states: jax.Array, hidden: tuple[int, ...]) -> jax.Array:
    return jax.nn.sigmoid(MLP(hidden, 1).apply(params, states)[:, 0])


def train_discriminator(expert_states: np.ndarray, unlabeled_states: np.ndarray, config: ORILConfig = ORILConfig()):
    """The discriminator's parameters and its loss at every update."""
    expert_states, unlabeled_states = (np.asarray(s, np.float32) for s in (expert_states, unlabeled_states))
    for name, s in (("expert", expert_states), ("unlabeled", unlabeled_states)):
        if s.ndim != 2 or len(s) == 0:
            raise ValueError(f"{name} states must be a non-empty (N, obs_dim) array, got shape {s.shape}")
    static = {name: getattr(config, name) for name in _STATIC}
    params, losses = _train(
        jnp.asarray(expert_states), jnp.asarray(unlabeled_states), jax.random.PRNGKey(config.seed), **static
    )
    return params, np.asarray(losses)


def discriminator_rewards(params, states: np.ndarray, config: ORILConfig = ORILConfig()) -> np.ndarray:
    """`R(s)` for every state, float32; in fixed-size chunks, so one compilation serves any count."""
    states = np.asarray(states, np.float32)
    chunk = min(APPLY_CHUNK, 1 << max(0, int(len(states) - 1).bit_length()))
    out = []
    for lo in range(0, len(states), chunk):
        part = states[lo : lo + chunk]
        padded = np.concatenate([part, np.zeros((chunk - len(part), states.shape[1]), np.float32)])
        out.append(np.asarray(_probabilities(params, jnp.asarray(padded), config.hidden))[: len(part)])
    return np.concatenate(out).astype(np.float32)


def oril_rewards(
    states: np.ndarray, expert_states: np.ndarray, config: ORILConfig = ORILConfig()
) -> tuple[np.ndarray, np.ndarray]:
    """Train on `expert_states` against `states` (the unlabeled ones), then label `states`;
    returns the rewards and the training losses."""
    params, losses = train_discriminator(expert_states, states, config)
    return discriminator_rewards(params, states, config), losses


def saturated(rewards: np.ndarray) -> np.ndarray:
    """The labels within `SATURATION` of 0 or 1: where the discriminator is sure either way."""
    return (rewards < SATURATION) | (rewards > 1.0 - SATURATION)


def oril_labeller(dataset: Dataset, experts: Dataset, config: ORILConfig) -> Labels:
    rewards, losses = oril_rewards(dataset.column("observation"), experts.column("observation"), config)
    tail = losses[-min(len(losses), 100) :]
    # A final loss far below 0 and most labels saturated: the PU risk diverged (module doc).
    return Labels(rewards, {"max_final_loss": float(tail.mean()), "saturated_labels": int(saturated(rewards).sum())})
