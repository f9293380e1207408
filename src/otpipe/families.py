"""Settings that depend on the dataset's family, not on the user: what the papers ran on
locomotion (the labellers' and learners' own defaults) and what they changed for AntMaze.

A pipeline config picks its family from its dataset (`DatasetConfig.family`, from the
generated name, the imported name or the dataset's env id), and its methods get these
settings under their own: paper defaults < family settings < the config's
`labellers.<name>` / `learners.<name>` < a method's own params.  So an AntMaze config
names no AntMaze hyperparameter, and any one it names wins.  The sources are in
docs/methods.md#antmaze-settings.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

Family = Literal["locomotion", "antmaze"]
FAMILIES: tuple[str, ...] = ("locomotion", "antmaze")


@dataclasses.dataclass(frozen=True)
class FamilySettings:
    labellers: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    learners: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    # A learner's settings that depend on the labeller it trains on: (labeller, learner) -> params.
    pairs: dict[tuple[str, str], dict[str, Any]] = dataclasses.field(default_factory=dict)
    rank_by: str = "return"  # how the top-K expert episodes are ranked (`data.experts`)
    eval_episodes: int = 10

    def labeller_params(self, labeller: str) -> dict[str, Any]:
        return dict(self.labellers.get(labeller, {}))

    def learner_params(self, labeller: str, learner: str) -> dict[str, Any]:
        return {**self.learners.get(learner, {}), **self.pairs.get((labeller, learner), {})}


SETTINGS = MappingProxyType(
    {
        "locomotion": FamilySettings(),
        "antmaze": FamilySettings(
            labellers={
                # OTR: beta 1 and no division of the exponent by the atom dimension.
                "ot": {"alpha": 5.0, "beta": 1.0, "divide_by_dim": False},
                "seabo": {"alpha": 1.0, "beta": 5.0, "bias": -1.0},
            },
            learners={
                # IQL's AntMaze settings: true (sparse) rewards r - 1.
                "iql": {"expectile": 0.9, "temperature": 10.0, "reward_scaling": "antmaze"},
                "td3bc": {"normalise_obs": False},
            },
            pairs={
                # OTR: its labels scaled as IQL scales locomotion rewards, then shifted by -2.
                ("ot", "iql"): {"reward_scaling": "locomotion", "reward_bias": -2.0},
            },
            rank_by="antmaze",
            eval_episodes=100,
        ),
    }
)


def family_of_name(name: str) -> Family:
    """The family of a D4RL-style dataset name or an env id (`antmaze-umaze-v2`,
    `AntMaze_UMaze-v5`, `hopper-medium`, `Hopper-v5`)."""
    return "antmaze" if name.lower().replace("_", "-").startswith("antmaze") else "locomotion"


def family_of_env(env_id: str) -> Family:
    """The family of a gymnasium env id, a namespaced one (`module:AntMaze_UMaze-v5`) too."""
    return family_of_name(str(env_id).rpartition(":")[2])


def family_of_dataset(path: str | Path) -> Family | None:
    """The family of the dataset folder at `path` from its env id, or None when it has
    no readable `dataset.json` yet (a folder a flow is still to write)."""
    try:
        env_id = json.loads((Path(path) / "dataset.json").read_text())["env_id"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return family_of_env(env_id)
