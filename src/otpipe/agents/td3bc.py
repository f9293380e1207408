"""TD3+BC (Fujimoto & Gu 2021): TD3 with a behaviour-cloning term in the actor's loss.

Pure functions over a `TD3BCState` pytree.  One update, in the paper's order:

1. critic: both Q(s, a) regress on `r + discount * mask * min Q_target(s', a')`, where
   `a'` is the target actor's action at s' plus Gaussian noise (std `policy_noise`,
   clipped at `noise_clip`), clipped to [-1, 1] (target policy smoothing);
2. every `policy_freq`-th update (delayed policy updates), with the new critic: the
   actor minimises `-lambda * mean Q1(s, pi(s)) + mean (pi(s) - a)**2`, with
   `lambda = alpha / mean |Q1(s, pi(s))|` held constant, and then both target
   networks track theirs by Polyak averaging.

In the fused loop the delay is a `lax.cond` on the state's update counter: only one
branch runs per update.  The off-updates still compute the actor's loss (a forward
pass), so each logged `actor_loss` is a mean over every update of its chunk.

States are standardised by the training data's mean and std + 1e-3
(`otpipe.nn.normalisation`): the statistics live in the state, applied to every
batch, and in the policy's metadata, applied at evaluation.  Rewards are used as
they are (the paper does not rescale locomotion rewards).  `TD3BCConfig(...).create()`
is the learner the shared loop trains.
"""

from __future__ import annotations

import flax
import jax
import jax.numpy as jnp
import numpy as np
import optax

from otpipe.agents.configs import TD3BCConfig
from otpipe.agents.learner import Learner
from otpipe.nn.networks import DeterministicPolicy, TwinCritic
from otpipe.nn.normalisation import standardise, standardiser
from otpipe.nn.transitions import configured_transitions


@flax.struct.dataclass
class TD3BCState:
    actor: dict
    critic: dict
    target_actor: dict
    target_critic: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    obs_mean: jnp.ndarray
    obs_std: jnp.ndarray
    rng: jax.Array  # the target policy noise
    steps: jnp.ndarray


def networks(act_dim: int, cfg: TD3BCConfig):
    return DeterministicPolicy(act_dim, cfg.hidden), TwinCritic(cfg.hidden)


def init(key, data, cfg: TD3BCConfig = TD3BCConfig()) -> TD3BCState:
    obs_dim, act_dim = data["observation"].shape[-1], data["action"].shape[-1]
    actor_net, critic_net = networks(act_dim, cfg)
    k_actor, k_critic, k_noise = jax.random.split(key, 3)
    actor = actor_net.init(k_actor, jnp.zeros((1, obs_dim)))["params"]
    critic = critic_net.init(k_critic, jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim)))["params"]
    obs_mean, obs_std = standardiser(data["observation"], cfg.normalise_obs, cfg.obs_std_eps)
    copy = lambda tree: jax.tree_util.tree_map(jnp.copy, tree)  # distinct buffers: the state is donated
    return TD3BCState(
        actor=actor,
        critic=critic,
        target_actor=copy(actor),
        target_critic=copy(critic),
        actor_opt=optax.adam(cfg.actor_lr).init(actor),
        critic_opt=optax.adam(cfg.critic_lr).init(critic),
        obs_mean=obs_mean,
        obs_std=obs_std,
        rng=k_noise,
        steps=jnp.zeros((), jnp.int32),
    )


def update(state: TD3BCState, batch: dict, cfg: TD3BCConfig) -> tuple[TD3BCState, dict]:
    actor_net, critic_net = networks(batch["action"].shape[-1], cfg)
    actor_tx, critic_tx = optax.adam(cfg.actor_lr), optax.adam(cfg.critic_lr)
    obs = standardise(batch["observation"], state.obs_mean, state.obs_std)
    next_obs = standardise(batch["next_observation"], state.obs_mean, state.obs_std)
    action = batch["action"]

    rng, k_noise = jax.random.split(state.rng)
    noise = jnp.clip(cfg.policy_noise * jax.random.normal(k_noise, action.shape), -cfg.noise_clip, cfg.noise_clip)
    next_action = jnp.clip(actor_net.apply({"params": state.target_actor}, next_obs) + noise, -1.0, 1.0)
    next_q = critic_net.apply({"params": state.target_critic}, next_obs, next_action).min(0)
    target = batch["reward"] + cfg.discount * batch["mask"] * next_q

    def critic_loss(params):
        q = critic_net.apply({"params": params}, obs, action)
        return ((q - target) ** 2).mean(-1).sum(), q  # MSE(Q1) + MSE(Q2)

    (c_loss, q), grads = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
    upd, critic_opt = critic_tx.update(grads, state.critic_opt, state.critic)
    critic = optax.apply_updates(state.critic, upd)

    def actor_loss(params):
        pi = actor_net.apply({"params": params}, obs)
        q1 = critic_net.apply({"params": critic}, obs, pi)[0]
        lam = jax.lax.stop_gradient(cfg.alpha / jnp.abs(q1).mean())
        bc = ((pi - action) ** 2).mean()
        return -lam * q1.mean() + bc, (bc, lam)

    def actor_step(_):
        (loss, aux), grads = jax.value_and_grad(actor_loss, has_aux=True)(state.actor)
        upd, actor_opt = actor_tx.update(grads, state.actor_opt, state.actor)
        actor = optax.apply_updates(state.actor, upd)
        targets = (
            optax.incremental_update(actor, state.target_actor, cfg.tau),
            optax.incremental_update(critic, state.target_critic, cfg.tau),
        )
        return actor, actor_opt, *targets, loss, aux

    def actor_held(_):
        loss, aux = actor_loss(state.actor)
        return state.actor, state.actor_opt, state.target_actor, state.target_critic, loss, aux

    steps = state.steps + 1
    actor, actor_opt, target_actor, target_critic, a_loss, (bc, lam) = jax.lax.cond(
        steps % cfg.policy_freq == 0, actor_step, actor_held, None
    )
    new = TD3BCState(
        actor, critic, target_actor, target_critic, actor_opt, critic_opt, state.obs_mean, state.obs_std, rng, steps
    )
    info = {
        "critic_loss": c_loss,
        "actor_loss": a_loss,
        "bc_loss": bc,
        "lambda": lam,
        "q1": q[0].mean(),
        "q2": q[1].mean(),
        "target_q": target.mean(),
    }
    return new, info


def prepare_data(dataset, cfg: TD3BCConfig = TD3BCConfig()) -> dict[str, np.ndarray]:
    """The labelled transitions, rewards scaled as configured, actions clipped; states raw
    (the state standardises each batch)."""
    return configured_transitions(dataset, cfg)


def learner(config: TD3BCConfig) -> Learner:
    return Learner(
        config=config, policy_kind="deterministic-tanh", init_fn=init, update_fn=update, prepare_fn=prepare_data
    )
