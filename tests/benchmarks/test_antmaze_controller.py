"""The AntMaze controller benchmark measures the snapshots it is given, and refuses one
trained elsewhere."""

import re

import pytest

from benchmarks import antmaze_controller
from otpipe.antmaze.controller import ENV_ID
from tests.helpers import write_random_policy


def test_each_snapshot_named_gets_its_three_rates(tmp_path, capsys):
    paths = [write_random_policy(tmp_path, f"step_{s:09d}", seed=s, hidden=(8, 8), env=ENV_ID) for s in (1, 2)]
    argv = ["--episodes", "1", "--samples", "2", "--waypoint-norm", "3", "10", "--open-ground-episodes", "1"]
    antmaze_controller.main([*argv, *map(str, ["--controller", *paths])])
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "antmaze-umaze: episodes reaching the evaluation goal within 700 steps, of 1"
    assert [line for line in out if not line.startswith("  ")][1:] == [str(p) for p in paths]
    rates = [line.split() for line in out[2:8]]
    assert [(r[1], r[3]) for r in rates] == [(n, way) for n in ("3", "10") for way in ("collector", "mean", "expected")]
    assert all(r[-1] == "0.0%" for r in rates)  # a random ant reaches nothing
    assert re.fullmatch(r"  open ground: target distance quartiles [\d.]+/[\d.]+/[\d.]+ m over \d+ steps", out[8])


def test_a_snapshot_of_another_env_is_refused(tmp_path):
    hopper = write_random_policy(tmp_path, "hopper-medium")
    with pytest.raises(SystemExit, match="Hopper-v5.*not in 'AntGoalReaching-v0'"):
        antmaze_controller.main(["--controller", str(hopper)])


def test_policies_are_compared_on_the_data_they_learnt_from_or_refused_without_it(tmp_path):
    with pytest.raises(SystemExit, match="--policy needs --data"):
        antmaze_controller.main(["--policy", str(tmp_path / "policy.safetensors")])
