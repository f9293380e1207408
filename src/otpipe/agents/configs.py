"""The learners' configs: typed, frozen, with the papers' defaults, and free of JAX.

A pipeline config is checked against these when it loads, and the flags below say
which datasets a learner reads, so that the callers (`otpipe.agents.train`, the
flows) hand it the right ones; none of that needs the numerical code, which each
config's `create()` imports when a learner is actually built:

    learner = IQLConfig(expectile=0.9).create()   # imports otpipe.agents.iql

Flags (class attributes): `needs_labels` (trains on a reward-labelled dataset),
`needs_experts` (also reads the expert demos), `trains_on_experts` (its dataset *is*
the expert demos), `stacks_on_cpu` (on a CPU its seeds train faster as one vmapped stack than
one at a time; where not, at most one seed a core: `loop.seed_groups`).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, ClassVar, Literal, get_args

from otpipe.nn.transitions import check_reward_scaling

if TYPE_CHECKING:
    from otpipe.agents.learner import Learner

RewardScaling = Literal["locomotion", "antmaze", "none"]  # see `otpipe.nn.transitions`
KernelInit = Literal["orthogonal", "he_normal"]  # see `otpipe.nn.networks.kernel_initializer`


@dataclasses.dataclass(frozen=True)
class LearnerConfig:
    """The base of every learner's config.

    A config is a frozen dataclass of typed fields whose defaults are the paper's: it
    is hashable (part of a static jit argument) and plain enough for pydantic to
    validate a pipeline config's `learners:` parameters against it.  It is checked
    when made: `hidden` becomes a tuple of positive widths (lists come from YAML and
    JSON), the fields named in `positive` must be > 0, and unknown keys are refused
    by pydantic too.  `create()` is the learner the loop trains.
    """

    __pydantic_config__: ClassVar[dict] = {"extra": "forbid"}
    name: ClassVar[str] = ""  # the key of `otpipe.agents.registry.LEARNERS`
    positive: ClassVar[tuple[str, ...]] = ("batch_size",)
    needs_labels: ClassVar[bool] = True
    needs_experts: ClassVar[bool] = False
    trains_on_experts: ClassVar[bool] = False
    stacks_on_cpu: ClassVar[bool] = True

    def __post_init__(self):
        hidden = tuple(int(w) for w in self.hidden)
        if not hidden or min(hidden) <= 0:
            raise ValueError(f"{type(self).__name__}.hidden={self.hidden!r} must be one or more positive layer widths")
        object.__setattr__(self, "hidden", hidden)
        for name in self.positive:
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"{type(self).__name__}.{name}={value!r} must be > 0")
        if hasattr(self, "reward_scaling"):
            check_reward_scaling(self.reward_scaling)

    @property
    def normalises_obs(self) -> bool:
        """Whether the train state holds `obs_mean`/`obs_std`, and so will the policy."""
        return bool(getattr(self, "normalise_obs", False))

    def create(self) -> Learner:
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class IQLConfig(LearnerConfig):
    """Defaults are the IQL paper's locomotion settings (docs/methods.md#iql).

    AntMaze: `expectile=0.9, temperature=10.0, reward_scaling="antmaze"`.
    """

    name: ClassVar[str] = "iql"
    hidden: tuple[int, ...] = (256, 256)
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    value_lr: float = 3e-4
    expectile: float = 0.7
    temperature: float = 3.0  # beta of the advantage weight
    max_weight: float = 100.0  # the advantage weight is clipped here
    discount: float = 0.99
    tau: float = 0.005
    batch_size: int = 256
    # The actor's learning rate decays to zero on a cosine over this many updates;
    # `otpipe.agents.registry.make_learner` sets it to the run's steps.
    max_steps: int = 1_000_000
    reward_scaling: RewardScaling = "locomotion"
    centre_rewards: bool = False  # the scaled rewards less their mean (before the bias)
    reward_bias: float = 0.0  # added after the scaling (OTR's AntMaze setting: -2 on its labels)
    action_clip: float = 1.0 - 1e-5  # keeps dataset actions inside the tanh-mean policy's reach

    positive: ClassVar = ("batch_size", "max_steps", "actor_lr", "critic_lr", "value_lr", "action_clip")

    def create(self) -> Learner:
        from otpipe.agents import iql

        return iql.learner(self)


@dataclasses.dataclass(frozen=True)
class TD3BCConfig(LearnerConfig):
    """Defaults are the TD3+BC paper's (docs/methods.md#td3bc); AntMaze: `normalise_obs=False`."""

    name: ClassVar[str] = "td3bc"
    hidden: tuple[int, ...] = (256, 256)
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha: float = 2.5  # weight of the Q term relative to the BC term
    discount: float = 0.99
    tau: float = 0.005
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    policy_freq: int = 2  # the actor and the targets update every policy_freq-th step
    batch_size: int = 256
    normalise_obs: bool = True
    obs_std_eps: float = 1e-3
    reward_scaling: RewardScaling = "none"
    # The rewards less their mean (after the scaling, before the bias): labels that are
    # mostly a constant shrink lambda = alpha / mean |Q| (docs/methods.md#td3bc)
    centre_rewards: bool = False
    reward_bias: float = 0.0  # added after the scaling
    action_clip: float = 1.0  # dataset actions clipped to +-action_clip

    positive: ClassVar = ("batch_size", "policy_freq", "actor_lr", "critic_lr", "obs_std_eps", "action_clip")

    def create(self) -> Learner:
        from otpipe.agents import td3bc

        return td3bc.learner(self)


@dataclasses.dataclass(frozen=True)
class BCConfig(LearnerConfig):
    """CORL's BC settings: 256x256 tanh actor, Adam 3e-4, batch 256, standardised states.
    It trains on the expert demos alone."""

    name: ClassVar[str] = "bc"
    needs_labels: ClassVar[bool] = False
    trains_on_experts: ClassVar[bool] = True
    hidden: tuple[int, ...] = (256, 256)
    lr: float = 3e-4
    batch_size: int = 256
    normalise_obs: bool = True
    obs_std_eps: float = 1e-3

    positive: ClassVar = ("batch_size", "lr", "obs_std_eps")

    def create(self) -> Learner:
        from otpipe.agents import bc

        return bc.learner(self)


@dataclasses.dataclass(frozen=True)
class TopFractionBCConfig(BCConfig):
    """BC's settings, on the best `top_fraction` of the dataset's episodes by true return."""

    name: ClassVar[str] = "bc10"
    trains_on_experts: ClassVar[bool] = False
    top_fraction: float = 0.1

    def __post_init__(self):
        super().__post_init__()
        if not 0 < self.top_fraction <= 1:
            raise ValueError(f"top_fraction={self.top_fraction} must be in (0, 1]")

    def create(self) -> Learner:
        from otpipe.agents import bc

        return bc.top_fraction_learner(self)


@dataclasses.dataclass(frozen=True)
class DemoDICEConfig(LearnerConfig):
    """Defaults are the paper's (docs/methods.md#demodice)."""

    name: ClassVar[str] = "demodice"
    needs_labels: ClassVar[bool] = False
    needs_experts: ClassVar[bool] = True
    # XLA:CPU runs the vmapped second-order gradients of its penalties slower than one
    # seed at a time (benchmarks/train.py): on a CPU its seeds train one per core.
    stacks_on_cpu: ClassVar[bool] = False
    hidden: tuple[int, ...] = (256, 256)
    actor_lr: float = 3e-4
    nu_lr: float = 3e-4
    disc_lr: float = 3e-4
    discount: float = 0.99
    alpha: float = 0.0  # the KL regulariser towards the union's behaviour
    disc_grad_penalty: float = 0.1
    nu_grad_penalty: float = 1e-4
    batch_size: int = 512  # of union and of expert transitions each
    normalise_obs: bool = True
    obs_std_eps: float = 1e-3
    # The networks' start and output layer. otpipe's: orthogonal kernels and a bias on
    # D's and nu's outputs. The authors' code: `kernel_init="he_normal"` on every layer
    # of all three networks and `output_bias=False` on D and nu.
    kernel_init: KernelInit = "orthogonal"
    output_bias: bool = True

    positive: ClassVar = ("batch_size", "actor_lr", "nu_lr", "disc_lr", "obs_std_eps")

    def __post_init__(self):
        super().__post_init__()
        if self.kernel_init not in get_args(KernelInit):
            choices = ", ".join(get_args(KernelInit))
            raise ValueError(f"DemoDICEConfig.kernel_init={self.kernel_init!r} must be one of {choices}")
        if self.alpha <= -1:
            raise ValueError(f"DemoDICEConfig.alpha={self.alpha} must be > -1 (it divides by 1 + alpha)")

    def create(self) -> Learner:
        from otpipe.agents import demodice

        return demodice.learner(self)
