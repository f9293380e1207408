"""DemoDICE (Kim et al., ICLR 2022): offline imitation from expert demos and unlabeled data.

No reward labels: it reads the expert demos D_E and the unlabeled data D_U directly
and learns from the union U = D_E + D_U (all transitions of both).  Each update
computes three losses from the same batch and the same (pre-update) parameters:

1. the discriminator D(s, a) (a logit): expert pairs 1, union pairs 0 (binary cross
   entropy), plus `disc_grad_penalty * (|grad c| - 1)**2` at interpolates between
   expert and union pairs and between two union pairs;
2. nu(s): `(1 - discount) E[nu(s0)] + (1 + alpha) log E_U exp(A / (1 + alpha))` with
   `A = -c(s, a) + discount * nu(s') - nu(s)` and the cost
   `c = log(1 / sigmoid(D) - 1)`, which is exactly `-D` (so that is how it is
   computed); plus `nu_grad_penalty * |grad nu|**2` at union states and at expert-union
   interpolates of s and of s';
3. the actor, a tanh-Gaussian: weighted BC on union pairs,
   `-E_U[w log pi(a | s)]` with `w = exp((A - max A) / (1 + alpha))` over its batch mean.

s0 ranges over the first states of the episodes of both datasets.  The expectation
in (2) is written as a log-mean-exp: the formula's logsumexp over the batch (docs/methods.md#demodice) differs
by the constant log(batch), so the gradients are the same.  As in the reference
formula, A bootstraps through terminal transitions (no absorbing states).  States
are standardised by the unlabeled data's mean and std + 1e-3, stored like TD3+BC's.
`DemoDICEConfig(...).create()` is the learner the shared loop trains, on
`prepare_data(unlabeled, experts)` with its own sampler `union_batch`.
"""

from __future__ import annotations

import flax
import jax
import jax.numpy as jnp
import numpy as np
import optax

from otpipe.agents.configs import DemoDICEConfig
from otpipe.agents.learner import Learner
from otpipe.nn.networks import Critic, GaussianPolicy, tanh_gaussian_log_prob
from otpipe.nn.normalisation import standardise, standardiser
from otpipe.nn.transitions import episode_starts

SAMPLED = ("observation", "action", "next_observation")  # the per-transition arrays of both datasets


@flax.struct.dataclass
class DemoDICEState:
    actor: dict
    nu: dict
    disc: dict
    actor_opt: optax.OptState
    nu_opt: optax.OptState
    disc_opt: optax.OptState
    obs_mean: jnp.ndarray
    obs_std: jnp.ndarray
    rng: jax.Array  # the interpolation weights of the gradient penalties
    steps: jnp.ndarray


def networks(act_dim: int, cfg: DemoDICEConfig):
    """(actor, nu(s), D(s, a)); the critic network serves as nu without an action."""
    actor = GaussianPolicy(act_dim, cfg.hidden, state_dependent_std=True, kernel_init=cfg.kernel_init)
    nu, disc = (Critic(cfg.hidden, kernel_init=cfg.kernel_init, out_bias=cfg.output_bias) for _ in range(2))
    return actor, nu, disc


def optimizers(cfg: DemoDICEConfig):
    return optax.adam(cfg.actor_lr), optax.adam(cfg.nu_lr), optax.adam(cfg.disc_lr)


def init(key, data, cfg: DemoDICEConfig = DemoDICEConfig()) -> DemoDICEState:
    obs_dim, act_dim = data["observation"].shape[-1], data["action"].shape[-1]
    actor_net, nu_net, disc_net = networks(act_dim, cfg)
    k_actor, k_nu, k_disc, k_rng = jax.random.split(key, 4)
    obs, act = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    actor = actor_net.init(k_actor, obs)["params"]
    nu = nu_net.init(k_nu, obs)["params"]
    disc = disc_net.init(k_disc, obs, act)["params"]
    actor_tx, nu_tx, disc_tx = optimizers(cfg)
    obs_mean, obs_std = standardiser(data["observation"], cfg.normalise_obs, cfg.obs_std_eps)
    return DemoDICEState(
        actor,
        nu,
        disc,
        actor_tx.init(actor),
        nu_tx.init(nu),
        disc_tx.init(disc),
        obs_mean,
        obs_std,
        k_rng,
        jnp.zeros((), jnp.int32),
    )


def advantage(nu, cost, obs, next_obs, discount: float):
    """A = -c(s, a) + discount * nu(s') - nu(s): the exponent of the actor's weights."""
    return -cost + discount * nu(next_obs) - nu(obs)


def discriminator_logits(state: DemoDICEState, obs, act, cfg: DemoDICEConfig) -> jnp.ndarray:
    """D(s, a) of a trained state on raw (unstandardised) states: the cost is -D."""
    _, _, disc_net = networks(act.shape[-1], cfg)
    return disc_net.apply({"params": state.disc}, standardise(obs, state.obs_mean, state.obs_std), act)


def advantages(state: DemoDICEState, obs, act, next_obs, cfg: DemoDICEConfig) -> jnp.ndarray:
    """A on raw (unstandardised) transitions, from a trained state's D and nu: what its
    actor's weights `exp(A / (1 + alpha))` are made of (`benchmarks.demodice_weights`)."""
    _, nu_net, _ = networks(act.shape[-1], cfg)
    norm = lambda s: standardise(s, state.obs_mean, state.obs_std)
    nu = lambda s: nu_net.apply({"params": state.nu}, s)
    cost = -discriminator_logits(state, obs, act, cfg)
    return advantage(nu, cost, norm(obs), norm(next_obs), cfg.discount)


def input_gradients(fn, x):
    """d fn(x_i) / d x_i for every row i (fn maps rows to scalars independently)."""
    return jax.grad(lambda x: fn(x).sum())(x)


def update(state: DemoDICEState, batch: dict, cfg: DemoDICEConfig) -> tuple[DemoDICEState, dict]:
    obs_dim, act_dim = batch["observation"].shape[-1], batch["action"].shape[-1]
    actor_net, nu_net, disc_net = networks(act_dim, cfg)
    actor_tx, nu_tx, disc_tx = optimizers(cfg)
    norm = lambda s: standardise(s, state.obs_mean, state.obs_std)
    u_obs, u_act, u_next = norm(batch["observation"]), batch["action"], norm(batch["next_observation"])
    e_obs, e_act, e_next = (
        norm(batch["expert_observation"]),
        batch["expert_action"],
        norm(batch["expert_next_observation"]),
    )
    init_obs = norm(batch["init_observation"])
    rng, k_mix, k_perm, k_nu = jax.random.split(state.rng, 4)
    n = u_obs.shape[0]

    def disc_loss(params):
        logit = lambda x: disc_net.apply({"params": params}, x[..., :obs_dim], x[..., obs_dim:])
        expert_in, union_in = jnp.concatenate([e_obs, e_act], -1), jnp.concatenate([u_obs, u_act], -1)
        d_expert, d_union = logit(expert_in), logit(union_in)
        bce = jax.nn.softplus(-d_expert).mean() + jax.nn.softplus(d_union).mean()
        mix = jax.random.uniform(k_mix, (n, 1))
        shuffled = union_in[jax.random.permutation(k_perm, n)]
        mixed = jnp.concatenate([mix * expert_in + (1 - mix) * union_in, mix * shuffled + (1 - mix) * union_in])
        grads = input_gradients(lambda x: -logit(x), mixed)  # of the cost c = -D
        penalty = ((jnp.sqrt((grads**2).sum(-1) + 1e-12) - 1.0) ** 2).mean()
        return bce + cfg.disc_grad_penalty * penalty, (bce, penalty, d_expert, d_union)

    (d_loss, (bce, d_penalty, d_expert, d_union)), d_grads = jax.value_and_grad(disc_loss, has_aux=True)(state.disc)
    cost = jax.lax.stop_gradient(-d_union)

    def nu_loss(params):
        nu = lambda s: nu_net.apply({"params": params}, s)
        adv = advantage(nu, cost, u_obs, u_next, cfg.discount)
        scale = 1.0 + cfg.alpha
        log_mean_exp = jax.nn.logsumexp(adv / scale) - jnp.log(n)
        linear = (1.0 - cfg.discount) * nu(init_obs).mean()
        mix = jax.random.uniform(k_nu, (n, 1))
        states = jnp.concatenate([u_obs, mix * e_obs + (1 - mix) * u_obs, mix * e_next + (1 - mix) * u_next])
        penalty = (input_gradients(nu, states) ** 2).sum(-1).mean()
        return linear + scale * log_mean_exp + cfg.nu_grad_penalty * penalty, (adv, penalty)

    (n_loss, (adv, nu_penalty)), n_grads = jax.value_and_grad(nu_loss, has_aux=True)(state.nu)
    weight = jnp.exp((adv - adv.max()) / (1.0 + cfg.alpha))
    weight = jax.lax.stop_gradient(weight / weight.mean())

    def actor_loss(params):
        mean, log_std = actor_net.apply({"params": params}, u_obs)
        return -(weight * tanh_gaussian_log_prob(mean, log_std, u_act)).mean()

    a_loss, a_grads = jax.value_and_grad(actor_loss)(state.actor)

    def step(tx, grads, opt, params):
        upd, opt = tx.update(grads, opt, params)
        return optax.apply_updates(params, upd), opt

    actor, actor_opt = step(actor_tx, a_grads, state.actor_opt, state.actor)
    nu, nu_opt = step(nu_tx, n_grads, state.nu_opt, state.nu)
    disc, disc_opt = step(disc_tx, d_grads, state.disc_opt, state.disc)
    new = DemoDICEState(
        actor, nu, disc, actor_opt, nu_opt, disc_opt, state.obs_mean, state.obs_std, rng, state.steps + 1
    )
    info = {
        "disc_loss": bce,
        "disc_grad_penalty": d_penalty,
        "nu_loss": n_loss,
        "nu_grad_penalty": nu_penalty,
        "actor_loss": a_loss,
        "expert_logit": d_expert.mean(),
        "union_logit": d_union.mean(),
        "adv": adv.mean(),
        "max_weight": weight.max(),
        # How the actor's weights move during training: the batch's effective sample (a
        # fraction of it) and the share of its weight on the demos' rows.
        "weight_effective_fraction": weight.mean() ** 2 / (weight**2).mean(),
    }
    if "from_expert" in batch:
        info["expert_weight_share"] = (weight * batch["from_expert"]).sum() / weight.sum()
    return new, info


def prepare_data(dataset, experts, cfg: DemoDICEConfig = DemoDICEConfig()) -> dict[str, np.ndarray]:
    """The unlabeled transitions, the expert ones (`expert_*`) and every episode's first state.

    Rewards are not read (a labelled dataset's are ignored).
    """
    if experts is None:
        raise ValueError("DemoDICE needs the expert demos as well as the unlabeled dataset")
    if (experts.meta.obs_dim, experts.meta.act_dim) != (dataset.meta.obs_dim, dataset.meta.act_dim):
        raise ValueError(
            f"expert dims {(experts.meta.obs_dim, experts.meta.act_dim)} differ from the dataset's "
            f"{(dataset.meta.obs_dim, dataset.meta.act_dim)}"
        )
    data = {k: dataset.column(k).astype(np.float32) for k in SAMPLED}
    data.update({f"expert_{k}": experts.column(k).astype(np.float32) for k in SAMPLED})
    data["init_observation"] = np.concatenate([episode_starts(dataset), episode_starts(experts)]).astype(np.float32)
    return data


def union_batch(key, data, cfg: DemoDICEConfig) -> dict:
    """A union batch (uniform over the rows of both datasets), an expert batch and initial states.

    The union is never built: a row index past the unlabeled rows reads the expert's.
    """
    k_union, k_expert, k_init = jax.random.split(key, 3)
    size = cfg.batch_size
    n_unlabeled, n_expert = data["observation"].shape[0], data["expert_observation"].shape[0]
    idx = jax.random.randint(k_union, (size,), 0, n_unlabeled + n_expert)
    from_expert = (idx >= n_unlabeled)[:, None]
    u, e = jnp.minimum(idx, n_unlabeled - 1), jnp.clip(idx - n_unlabeled, 0, n_expert - 1)
    batch = {k: jnp.where(from_expert, data[f"expert_{k}"][e], data[k][u]) for k in SAMPLED}
    batch["from_expert"] = from_expert[:, 0].astype(jnp.float32)  # for the history's trace of the weights
    e = jax.random.randint(k_expert, (size,), 0, n_expert)
    batch.update({f"expert_{k}": data[f"expert_{k}"][e] for k in SAMPLED})
    batch["init_observation"] = data["init_observation"][
        jax.random.randint(k_init, (size,), 0, data["init_observation"].shape[0])
    ]
    return batch


def learner(config: DemoDICEConfig) -> Learner:
    return Learner(
        config=config,
        policy_kind="tanh-gaussian",
        init_fn=init,
        update_fn=update,
        prepare_fn=prepare_data,
        sample_fn=union_batch,
    )
