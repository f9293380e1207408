"""Dataset summaries: `otpipe data info` and the flow's behaviour score."""

import numpy as np
import pytest

from otpipe.data.info import behaviour_score, dataset_info
from tests.helpers import random_transitions


def test_behaviour_score_is_the_info_mean_normalized_return(make_dataset):
    path = make_dataset(lengths=(5, 8, 3, 1))
    info = dataset_info(path)
    assert info["episodes"] == 4 and info["transitions"] == 17
    assert behaviour_score(path) == pytest.approx(info["normalized_returns"]["mean"], abs=0)
    # reference scores 0 and 100: normalized = 100 * mean return / 100
    assert behaviour_score(path) == pytest.approx(100 * info["returns"]["mean"] / 100)


def test_behaviour_score_needs_rewards_and_reference_scores(make_dataset):
    assert behaviour_score(make_dataset(rewards=False)) is None
    assert dataset_info(make_dataset(rewards=False, seed=1))["normalized_returns"] is None


def test_behaviour_score_without_reference_scores_is_none(tmp_path):
    from otpipe.data.schema import DatasetMeta, make_table, write_dataset

    path = tmp_path / "noref"
    write_dataset(
        path, make_table(**random_transitions((4, 6), 3, 2, 0, True)), DatasetMeta("noref", "CustomEnv-v0", 3, 2)
    )
    assert dataset_info(path)["returns"] is not None
    assert behaviour_score(path) is None


def test_a_labelled_dataset_reports_true_returns_and_labels_apart(make_dataset, tmp_path):
    from otpipe.labelling.label import label_dataset

    source = make_dataset(lengths=(5, 8, 3))
    labelled = label_dataset(source, tmp_path / "labelled", method="seabo", experts=1).path
    info, plain = dataset_info(labelled), dataset_info(source)
    assert (
        info["returns"] == plain["returns"] and info["normalized_returns"] == plain["normalized_returns"]
    )  # the true ones
    assert info["labels"]["labeller"] == "seabo" and info["labels"]["return"] != plain["returns"]
    assert plain["labels"] is None
    assert behaviour_score(labelled) == behaviour_score(source)  # from the true rewards, not the labels


@pytest.mark.parametrize(
    "reaching, score",
    [
        ({"collector_episodes": 4, "reached_eval_goal": 0.5, "reached_eval_goal_in_time": 0.25}, 25.0),
        ({"collector_episodes": 4, "reached_eval_goal": 0.25}, 25.0),  # made before the time limit was recorded
        (None, None),
    ],
)
def test_a_goal_reaching_datasets_behaviour_score_is_its_collectors_success_rate(tmp_path, reaching, score):
    """AntMaze data ends an episode at every step at the goal: one-step episodes of return 1
    would make the mean return ~100 however seldom the collector got there. A success is an
    arrival within the evaluation's time limit where the data says when that was."""
    from otpipe.data.schema import DatasetMeta, make_table, write_dataset

    cols = random_transitions((20, 1, 1, 1), 29, 8, 0, True)  # a walk to the goal, then three steps on it
    cols["reward"] = cols["terminal"].astype(np.float32)
    source = {"goal_reaching": reaching} if reaching else {}
    meta = DatasetMeta("antmaze-umaze", "AntMaze_UMaze-v5", 29, 8, ref_min_score=0.0, ref_max_score=1.0, source=source)
    path = write_dataset(tmp_path / "maze", make_table(**cols), meta).path
    assert dataset_info(path)["normalized_returns"]["mean"] == pytest.approx(100.0)  # what the score must not be
    assert behaviour_score(path) == (None if score is None else pytest.approx(score))
