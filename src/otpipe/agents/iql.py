"""Implicit Q-learning (Kostrikov, Nair & Levine 2021), after ikostrikov's implementation.

Pure functions over an `IQLState` pytree.  One update, in the paper's order:

1. V: expectile regression of V(s) towards min of the *target* twin Q(s, a);
2. actor: advantage-weighted log-likelihood of the dataset action, weight
   `exp(temperature * (Q_target(s, a) - V(s)))` clipped at `max_weight`, V the new one;
3. Q: regression of both Q(s, a) towards `r + discount * mask * V(s')`, V the new one;
4. the target Q tracks Q by Polyak averaging.

`IQLConfig(...).create()` is the learner the shared loop (`otpipe.agents.loop`) trains;
`prepare_data` turns a labelled dataset into the arrays it trains on.
"""

from __future__ import annotations

import flax
import jax
import jax.numpy as jnp
import numpy as np
import optax

from otpipe.agents import weighting
from otpipe.agents.configs import IQLConfig
from otpipe.agents.learner import Learner
from otpipe.nn.networks import Critic, GaussianPolicy, TwinCritic, gaussian_log_prob
from otpipe.nn.transitions import configured_transitions


@flax.struct.dataclass
class IQLState:
    actor: dict
    critic: dict
    target_critic: dict
    value: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    value_opt: optax.OptState
    steps: jnp.ndarray


def expectile_loss(diff: jnp.ndarray, expectile: float) -> jnp.ndarray:
    """Asymmetric squared error |expectile - 1(diff < 0)| * diff**2, elementwise."""
    weight = jnp.where(diff > 0, expectile, 1.0 - expectile)
    return weight * diff**2


def advantage_weights(q: jnp.ndarray, v: jnp.ndarray, temperature: float, max_weight: float) -> jnp.ndarray:
    return jnp.minimum(jnp.exp(temperature * (q - v)), max_weight)


def advantages(state: IQLState, batch: dict, cfg: IQLConfig) -> jnp.ndarray:
    """min of the target twin Q(s, a) minus V(s) on `batch`: the exponent of the actor's
    weights over the temperature."""
    _, critic_net, value_net = networks(batch["action"].shape[-1], cfg)
    q = critic_net.apply({"params": state.target_critic}, batch["observation"], batch["action"]).min(0)
    return q - value_net.apply({"params": state.value}, batch["observation"])


def weight_spread(adv: np.ndarray, temperature: float, max_weight: float, top: float = 0.05) -> dict[str, float]:
    """How the actor's weights at `temperature` spread over rows with advantages `adv`:
    `weighting.spread` (effective sample fraction, the heaviest `top`'s share) and the
    fraction at the clip."""
    w = np.asarray(advantage_weights(jnp.asarray(adv), 0.0, temperature, max_weight), np.float64)
    return {**weighting.spread(w, top), "clipped_fraction": float(np.mean(w >= max_weight))}


def networks(act_dim: int, cfg: IQLConfig):
    actor = GaussianPolicy(act_dim, cfg.hidden, state_dependent_std=False, tanh_mean=True)
    return actor, TwinCritic(cfg.hidden), Critic(cfg.hidden)


def optimizers(cfg: IQLConfig):
    actor_tx = optax.adam(optax.cosine_decay_schedule(cfg.actor_lr, cfg.max_steps))
    return actor_tx, optax.adam(cfg.critic_lr), optax.adam(cfg.value_lr)


def init(key, data, cfg: IQLConfig = IQLConfig()) -> IQLState:
    obs_dim, act_dim = data["observation"].shape[-1], data["action"].shape[-1]
    actor_net, critic_net, value_net = networks(act_dim, cfg)
    k_actor, k_critic, k_value = jax.random.split(key, 3)
    obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    actor = actor_net.init(k_actor, obs)["params"]
    critic = critic_net.init(k_critic, obs, act)["params"]
    value = value_net.init(k_value, obs)["params"]
    actor_tx, critic_tx, value_tx = optimizers(cfg)
    return IQLState(
        actor=actor,
        critic=critic,
        target_critic=jax.tree_util.tree_map(jnp.copy, critic),  # distinct buffers: the state is donated
        value=value,
        actor_opt=actor_tx.init(actor),
        critic_opt=critic_tx.init(critic),
        value_opt=value_tx.init(value),
        steps=jnp.zeros((), jnp.int32),
    )


def update(state: IQLState, batch: dict, cfg: IQLConfig) -> tuple[IQLState, dict]:
    actor_net, critic_net, value_net = networks(batch["action"].shape[-1], cfg)
    actor_tx, critic_tx, value_tx = optimizers(cfg)
    obs, action = batch["observation"], batch["action"]
    target_q = critic_net.apply({"params": state.target_critic}, obs, action).min(0)

    def value_loss(params):
        v = value_net.apply({"params": params}, obs)
        return expectile_loss(target_q - v, cfg.expectile).mean(), v

    (v_loss, v), grads = jax.value_and_grad(value_loss, has_aux=True)(state.value)
    upd, value_opt = value_tx.update(grads, state.value_opt, state.value)
    value = optax.apply_updates(state.value, upd)

    v_new = value_net.apply({"params": value}, obs)
    weights = advantage_weights(target_q, v_new, cfg.temperature, cfg.max_weight)

    def actor_loss(params):
        mean, log_std = actor_net.apply({"params": params}, obs)
        return -(weights * gaussian_log_prob(mean, log_std, action)).mean()

    a_loss, grads = jax.value_and_grad(actor_loss)(state.actor)
    upd, actor_opt = actor_tx.update(grads, state.actor_opt, state.actor)
    actor = optax.apply_updates(state.actor, upd)

    next_v = value_net.apply({"params": value}, batch["next_observation"])
    target = batch["reward"] + cfg.discount * batch["mask"] * next_v

    def critic_loss(params):
        q = critic_net.apply({"params": params}, obs, action)
        return ((q - target) ** 2).sum(0).mean(), q

    (c_loss, q), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
    upd, critic_opt = critic_tx.update(grads, state.critic_opt, state.critic)
    critic = optax.apply_updates(state.critic, upd)

    target_critic = optax.incremental_update(critic, state.target_critic, cfg.tau)
    new = IQLState(actor, critic, target_critic, value, actor_opt, critic_opt, value_opt, state.steps + 1)
    info = {
        "value_loss": v_loss,
        "actor_loss": a_loss,
        "critic_loss": c_loss,
        "v": v.mean(),
        "q1": q[0].mean(),
        "q2": q[1].mean(),
        "adv": (target_q - v_new).mean(),
        "weight": weights.mean(),
    }
    return new, info


def prepare_data(dataset, cfg: IQLConfig = IQLConfig()) -> dict[str, np.ndarray]:
    """The arrays IQL trains on: rewards scaled, `mask = 1 - terminal`, actions clipped.

    Observations are not normalised (as in the paper).
    """
    return configured_transitions(dataset, cfg)


def learner(config: IQLConfig) -> Learner:
    return Learner(
        config=config, policy_kind="gaussian-tanh-mean", init_fn=init, update_fn=update, prepare_fn=prepare_data
    )
