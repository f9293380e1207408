import json

import numpy as np
import pytest

from otpipe.agents.configs import IQLConfig, TD3BCConfig
from otpipe.agents.iql import prepare_data as iql_data
from otpipe.agents.td3bc import prepare_data as td3bc_data
from otpipe.config import PipelineConfig
from otpipe.data.schema import read_dataset
from otpipe.families import family_of_dataset, family_of_name
from otpipe.nn.transitions import labelled_transitions, locomotion_reward_scale

METHODS = [
    {"labeller": "true"},
    {"labeller": "ot"},
    {"labeller": "ot", "variant": "10demos", "experts": {"top_k": 10}},
    {"labeller": "seabo"},
    {"labeller": "ot", "learner": "td3bc"},
]


def pipeline(dataset: dict, **fields) -> PipelineConfig:
    return PipelineConfig.model_validate({"name": "p", "dataset": dataset, "methods": METHODS, **fields})


def by_name(cfg: PipelineConfig) -> dict:
    return {m.name: m for m in cfg.resolved()}


@pytest.mark.parametrize(
    "name, family",
    [
        ("antmaze-umaze", "antmaze"),
        ("antmaze-medium-play-v2", "antmaze"),
        ("AntMaze_UMaze-v5", "antmaze"),
        ("hopper-medium", "locomotion"),
        ("Hopper-v5", "locomotion"),
        ("ant-medium", "locomotion"),  # the Ant locomotion task is no maze
    ],
)
def test_the_family_comes_from_the_dataset_or_env_name(name, family):
    assert family_of_name(name) == family


def test_an_antmaze_config_gets_the_papers_antmaze_settings_without_naming_them():
    methods = by_name(pipeline({"make": "antmaze-umaze"}))
    true, ot, ot10, seabo, td3bc = (
        methods[n] for n in ("iql+true", "iql+ot", "iql+ot@10demos", "iql+seabo", "td3bc+ot")
    )
    # IQL on the sparse true reward: expectile 0.9, temperature 10, r - 1.
    assert (true.learner_config.expectile, true.learner_config.temperature) == (0.9, 10.0)
    assert (true.learner_config.reward_scaling, true.learner_config.reward_bias) == ("antmaze", 0.0)
    # OTR: alpha 5, beta 1, no division by d; its labels scaled like locomotion rewards, then -2.
    for m in (ot, ot10):
        c = m.labeller_config
        assert (c.alpha, c.beta, c.divide_by_dim) == (5.0, 1.0, False)
        assert (m.learner_config.reward_scaling, m.learner_config.reward_bias) == ("locomotion", -2.0)
        assert m.learner_config.expectile == 0.9
    assert (seabo.labeller_config.alpha, seabo.labeller_config.beta, seabo.labeller_config.bias) == (1.0, 5.0, -1.0)
    assert td3bc.learner_config.normalise_obs is False
    # Experts ranked by return / (1e-4 + |start x, y|), a method's own experts too; 100 evaluation episodes.
    assert {m.experts.rank_by for m in methods.values()} == {"antmaze"} and ot10.experts.top_k == 10


def test_a_locomotion_config_keeps_the_papers_locomotion_defaults():
    cfg = pipeline({"make": "hopper-medium"})
    ot = by_name(cfg)["iql+ot"]
    assert (ot.labeller_config.beta, ot.labeller_config.divide_by_dim) == (5.0, True)
    assert (ot.learner_config.expectile, ot.learner_config.reward_scaling, ot.learner_config.reward_bias) == (
        0.7,
        "locomotion",
        0.0,
    )
    assert ot.experts.rank_by == "return" and cfg.evaluation.episodes == 10


def test_what_a_config_says_wins_over_the_family():
    cfg = pipeline(
        {"make": "antmaze-umaze"},
        labellers={"ot": {"beta": 2.0}},
        learners={"iql": {"expectile": 0.8}},
        experts={"top_k": 1, "rank_by": "return"},
        evaluation={"episodes": 7},
    )
    ot = by_name(cfg)["iql+ot"]
    assert ot.labeller_config.beta == 2.0 and ot.labeller_config.divide_by_dim is False
    assert ot.learner_config.expectile == 0.8 and ot.learner_config.reward_bias == -2.0
    assert ot.experts.rank_by == "return" and cfg.evaluation.episodes == 7
    # A method's own params win over the family's pair settings.
    cfg = PipelineConfig.model_validate(
        {
            "name": "p",
            "dataset": {"make": "antmaze-umaze"},
            "methods": [{"labeller": "ot", "learner_params": {"reward_bias": 0.0}}],
        }
    )
    assert cfg.resolved()[0].learner_config.reward_bias == 0.0


def test_a_dataset_folder_tells_its_family_by_its_env_id(make_dataset, tmp_path):
    maze = make_dataset(obs_dim=29, act_dim=8, env_id="AntMaze_UMaze-v5", name="maze")
    hopper = make_dataset(name="hop")
    assert family_of_dataset(maze) == "antmaze" and family_of_dataset(hopper) == "locomotion"
    assert family_of_dataset(tmp_path / "not-written-yet") is None
    assert pipeline({"path": str(maze)}).evaluation.episodes == 100
    assert pipeline({"path": str(tmp_path / "nothing")}).family == "locomotion"
    # Said outright, the family wins over what the data would tell.
    assert pipeline({"path": str(maze), "family": "locomotion"}).evaluation.episodes == 10
    assert json.loads((maze / "dataset.json").read_text())["env_id"] == "AntMaze_UMaze-v5"


def test_the_reward_bias_is_added_after_the_scaling(make_dataset):
    dataset = read_dataset(make_dataset())
    raw = dataset.column("reward").astype(np.float32)
    scaled = labelled_transitions(dataset, "locomotion", 1.0, reward_bias=-2.0)["reward"]
    np.testing.assert_allclose(scaled, raw * locomotion_reward_scale(dataset) - 2.0, rtol=1e-6)
    np.testing.assert_allclose(labelled_transitions(dataset, "antmaze", 1.0)["reward"], raw - 1.0, rtol=1e-6)


def test_centred_rewards_lose_their_mean_after_the_scaling_and_before_the_bias(make_dataset):
    dataset = read_dataset(make_dataset())
    raw = dataset.column("reward").astype(np.float64)
    scaled = raw * locomotion_reward_scale(dataset)
    centred = labelled_transitions(dataset, "locomotion", 1.0, reward_bias=0.5, centre=True)["reward"]
    assert abs(scaled.mean()) > 1.0  # else centring would change nothing here
    np.testing.assert_allclose(centred, scaled - scaled.mean() + 0.5, rtol=1e-5, atol=1e-5)
    # The learners pass their config's flag through.
    assert abs(float(td3bc_data(dataset, TD3BCConfig(centre_rewards=True))["reward"].mean())) < 1e-4
    assert abs(float(td3bc_data(dataset, TD3BCConfig())["reward"].mean()) - raw.mean()) < 1e-4
    assert abs(float(iql_data(dataset, IQLConfig(centre_rewards=True))["reward"].mean())) < 1e-4
