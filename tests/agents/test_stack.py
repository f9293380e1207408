"""Seeds stacked in one compiled program: each seed as if trained alone, exact resume of a
stack, falling back past unreadable checkpoints, and stopping on divergence."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import jax
import numpy as np
import pytest

from otpipe.agents import loop
from otpipe.agents.demodice import DemoDICEConfig
from otpipe.agents.iql import IQLConfig
from otpipe.agents.td3bc import TD3BCConfig
from tests.helpers import OBS_DIM, TINY, losses, random_data, tiny_learner, with_xla_flags

SMALL = dict(hidden=(32, 32), batch_size=32)


def demodice_data(seed=0) -> dict[str, np.ndarray]:
    data = {k: v for k, v in random_data(seed).items() if k in ("observation", "action", "next_observation")}
    data.update({f"expert_{k}": v[:16] for k, v in list(data.items())})
    data["init_observation"] = data["observation"][:4]
    return data


def named_leaves(state) -> dict[str, np.ndarray]:
    return {jax.tree_util.keystr(p): np.asarray(x) for p, x in jax.tree_util.tree_flatten_with_path(state)[0]}


def gauge(path: str) -> bool:
    # DemoDICE's nu loss does not change when nu shifts by a constant, so the gradient of
    # nu's output bias is zero in exact arithmetic: Adam turns its rounding noise into
    # steps of the learning rate's size, and that bias (with its moments) drifts apart
    # between any two runs that round differently.  Nothing depends on it.
    return path.startswith((".nu['MLP_0']['Dense_2']['bias']", ".nu_opt")) and "Dense_2']['bias']" in path


@pytest.mark.parametrize(
    "learner, data",
    [
        (IQLConfig(**SMALL, max_steps=300).create(), random_data()),
        (TD3BCConfig(**SMALL).create(), random_data()),
        (DemoDICEConfig(**SMALL).create(), demodice_data()),
    ],
    ids=["iql", "td3bc", "demodice"],
)
def test_stacked_seeds_match_each_seed_trained_alone(learner, data):
    stacked = loop.train_stack(learner, data, 300, seeds=[3, 1, 4], log_every=100)
    alone, history = loop.train_offline(learner, data, 300, seed=1, log_every=100)

    assert int(stacked.states[1].steps) == 300  # TD3+BC's delayed updates counted once for the stack
    together, apart = named_leaves(stacked.states[1]), named_leaves(alone)
    assert together.keys() == apart.keys()
    for path, value in apart.items():
        if not gauge(path):
            np.testing.assert_allclose(together[path], value, rtol=2e-4, atol=2e-5, err_msg=path)
    for a, b in zip(losses(stacked.histories[1]), losses(history)):
        for key in a:
            np.testing.assert_allclose(a[key], b[key], rtol=1e-3, atol=1e-5, err_msg=key)
    # The other seeds trained on batches of their own.
    first_layer = ".actor['MLP_0']['Dense_0']['kernel']"
    assert not np.allclose(named_leaves(stacked.states[3])[first_layer], apart[first_layer])


class Interrupted(Exception):
    pass


def crash_at(step):
    def on_log(record):
        if record["step"] == step:
            raise Interrupted

    return on_log


def dirs(root, seeds):
    return {seed: root / f"seed{seed}" for seed in seeds}


def test_a_stack_resumes_bit_for_bit_and_reports_every_seed(tmp_path):
    learner, data = tiny_learner(), random_data()
    kwargs = dict(seeds=[0, 5], log_every=10, checkpoint_every=20)
    logged = []
    full = loop.train_stack(
        learner, data, 40, checkpoint_dirs=dirs(tmp_path / "a", [0, 5]), on_log=logged.append, **kwargs
    )
    assert [r["step"] for r in logged] == [10, 20, 30, 40]
    assert sorted(logged[0]["seeds"]) == [0, 5] and logged[0]["time/updates_per_s"] > 0
    assert logged[-1]["seeds"][5] == full.histories[5][-1]

    crash = crash_at(30)

    def slow_then_crash(record):  # a first stretch of over a second before step 20's record
        if record["step"] == 10:
            time.sleep(1.0)
        crash(record)

    with pytest.raises(Interrupted):
        loop.train_stack(
            learner, data, 40, checkpoint_dirs=dirs(tmp_path / "b", [0, 5]), on_log=slow_then_crash, **kwargs
        )
    t0 = time.perf_counter()
    resumed = loop.train_stack(learner, data, 40, checkpoint_dirs=dirs(tmp_path / "b", [0, 5]), **kwargs)
    call_s = time.perf_counter() - t0
    assert resumed.resumed_at == 20 and full.resumed_at == 0
    # The training's time counts the stretch before the interruption (step 20's record,
    # which the checkpoint carries, over a second) and adds this call's (no longer than the
    # call). Not `elapsed_s > call_s`: a loaded machine can spend over a second of the call
    # before its clock starts (building and restoring the states).
    elapsed = [r[loop.ELAPSED] for r in resumed.histories[0]]
    assert elapsed == sorted(elapsed) and elapsed[1] > 1.0 and elapsed[2] > elapsed[1]
    assert elapsed[1] < resumed.elapsed_s <= elapsed[1] + call_s and resumed.elapsed_s >= elapsed[-1]
    for seed in (0, 5):
        for path, value in named_leaves(full.states[seed]).items():
            np.testing.assert_array_equal(named_leaves(resumed.states[seed])[path], value, err_msg=path)
        assert losses(resumed.histories[seed]) == losses(full.histories[seed])
        # Each seed's checkpoints are in its own folder, in the format of a seed trained alone.
        assert [p.name for _, p in loop.checkpoints(tmp_path / "b" / f"seed{seed}")] == [
            "step_000000040.safetensors",
            "step_000000020.safetensors",
        ]
    alone, _ = loop.train_offline(learner, data, 40, seed=5, log_every=10, checkpoint_dir=tmp_path / "b" / "seed5")
    for path, value in named_leaves(resumed.states[5]).items():  # a finished seed, read back alone
        np.testing.assert_array_equal(named_leaves(alone)[path], value)


def spoil(path, how):
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2] if how == "truncate" else b"\x00" * 16 + raw[16:])


@pytest.mark.parametrize("how", ["truncate", "garble"])
def test_an_unreadable_latest_checkpoint_falls_back_to_the_one_before(tmp_path, how):
    learner, data = tiny_learner(), random_data()
    kwargs = dict(seed=2, log_every=10, checkpoint_every=20)
    full, full_history = loop.train_offline(learner, data, 40, checkpoint_dir=tmp_path / "a", **kwargs)

    with pytest.raises(Interrupted):
        loop.train_offline(learner, data, 60, checkpoint_dir=tmp_path / "b", on_log=crash_at(50), **kwargs)
    spoil(loop.checkpoint_path(tmp_path / "b", 40), how)  # the latest, killed while being written
    with pytest.warns(UserWarning, match="step_000000040.safetensors: unreadable checkpoint skipped"):
        state, history = loop.train_offline(learner, data, 40, checkpoint_dir=tmp_path / "b", **kwargs)
    for path, value in named_leaves(full).items():
        np.testing.assert_array_equal(named_leaves(state)[path], value, err_msg=path)
    assert losses(history) == losses(full_history)

    for _, path in loop.checkpoints(tmp_path / "b"):
        spoil(path, how)
    with pytest.warns(UserWarning, match="unreadable checkpoint skipped"):
        state, history = loop.train_offline(learner, data, 40, checkpoint_dir=tmp_path / "b", **kwargs)
    assert losses(history) == losses(full_history)  # started over, and ended where it would have


def test_seeds_resume_from_the_latest_step_they_all_have(tmp_path):
    learner, data = tiny_learner(), random_data()
    kwargs = dict(seeds=[0, 1], log_every=10, checkpoint_every=20)
    full = loop.train_stack(learner, data, 40, checkpoint_dirs=dirs(tmp_path / "a", [0, 1]), **kwargs)
    with pytest.raises(Interrupted):
        loop.train_stack(learner, data, 60, checkpoint_dirs=dirs(tmp_path / "b", [0, 1]), on_log=crash_at(50), **kwargs)
    # Killed after seed 0 saved step 40 and before seed 1 did.
    loop.checkpoint_path(tmp_path / "b" / "seed1", 40).unlink()
    with pytest.warns(UserWarning, match="resume from step 20, the latest they all have"):
        resumed = loop.train_stack(learner, data, 40, checkpoint_dirs=dirs(tmp_path / "b", [0, 1]), **kwargs)
    assert resumed.resumed_at == 20
    for seed in (0, 1):
        assert losses(resumed.histories[seed]) == losses(full.histories[seed])


def test_a_diverging_training_stops_before_saving_anything_of_it(tmp_path):
    learner, data = tiny_learner(), random_data()
    data["reward"][7] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no checkpoint is written, so none is ever unreadable
        diverged = r"iql seed 0 diverged: non-finite .*critic_loss.* in updates 1\.\.10"
        with pytest.raises(loop.TrainingDiverged, match=diverged):
            loop.train_offline(learner, data, 40, seed=0, log_every=10, checkpoint_every=10, checkpoint_dir=tmp_path)
    assert loop.checkpoints(tmp_path) == []


def test_the_stack_holds_the_shared_update_count_once():
    learner, data = tiny_learner(), random_data()
    stack, _ = loop.start(learner, data, [0, 1, 2])
    assert stack["key"].shape == (3, 2) and np.shape(stack["learner"].steps) == ()
    assert stack["learner"].actor["MLP_0"]["Dense_0"]["kernel"].shape == (3, OBS_DIM, TINY["hidden"][0])
    alone, _ = loop.start(learner, data, [1])
    assert alone["key"].shape == (2,)  # one seed: its own state, no seed axis
    for a, b in zip(jax.tree_util.tree_leaves(loop.seed_of(stack, 1)), jax.tree_util.tree_leaves(alone)):
        np.testing.assert_array_equal(a, b)


SHARDED = """
import jax, numpy as np
from otpipe.agents import loop
from tests.agents.test_loop import random_data, tiny_learner
assert len(jax.devices()) == 2
learner, data = tiny_learner(), random_data()
stack, _ = loop.start(learner, data, [0, 1])
assert len(stack["key"].sharding.device_set) == 2  # a seed per device
assert len(loop.start(learner, data, [0, 1, 2])[0]["key"].sharding.device_set) == 1  # 3 seeds do not split in 2
strip = lambda h: [{k: v for k, v in r.items() if not k.startswith("time/")} for r in h]
pairs = lambda run, other, seed: zip(*(jax.tree_util.tree_leaves(r.states[seed]) for r in (run, other)))
for fused in (False, True):  # the fused alone runs last: the stack of four below compares with them
    alone = {seed: loop.train_stack(learner, data, 100, seeds=[seed], log_every=50, fused=fused) for seed in (1, 2)}
    # a seed per device: each device runs the plain update; in the fused loop (the default)
    # each seed is bit for bit its run alone, one call per update rounds a little apart
    run = loop.train_stack(learner, data, 100, seeds=[1, 2], log_every=50, fused=fused)
    for seed in (1, 2):
        for a, b in pairs(run, alone[seed], seed):
            np.testing.assert_allclose(a, b, rtol=0 if fused else 2e-4, atol=0 if fused else 2e-5)
        if fused:
            assert strip(run.histories[seed]) == strip(alone[seed].histories[seed])
# two seeds per device: each device runs its own stack of two
run = loop.train_stack(learner, data, 100, seeds=[0, 1, 2, 3], log_every=50)
for seed in (1, 2):
    for a, b in pairs(run, alone[seed], seed):
        np.testing.assert_allclose(a, b, rtol=2e-4, atol=2e-5)
print("ok")
"""


def test_a_stack_splits_its_seeds_over_several_devices():
    root = Path(__file__).resolve().parents[2]
    env = with_xla_flags("--xla_force_host_platform_device_count=2")
    env["PYTHONPATH"] = os.pathsep.join([str(root / "src"), str(root), env.get("PYTHONPATH", "")])
    done = subprocess.run(
        [sys.executable, "-c", SHARDED], env=env, cwd=root, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]


def test_seeds_train_together_by_default_where_it_was_measured_faster(monkeypatch):
    iql, demodice = tiny_learner(), DemoDICEConfig(**SMALL).create()
    monkeypatch.delenv("OTPIPE_STACKED", raising=False)
    assert jax.default_backend() == "cpu" and len(jax.local_devices()) == 1  # how the tests run
    assert loop.seed_groups(iql, [0, 1]) == loop.seed_groups(demodice, [0, 1]) == [[0], [1]]
    monkeypatch.setattr(jax, "local_devices", lambda: [object(), object()])  # the cores made devices
    assert loop.seed_groups(iql, [0, 1, 2]) == [[0, 1, 2]]
    # DemoDICE: a seed per core, each core running the plain update; a seed left over alone
    assert loop.seed_groups(demodice, [0, 1, 2, 3]) == [[0, 1], [2, 3]]
    assert loop.seed_groups(demodice, [5, 6, 7]) == [[5, 6], [7]]
    monkeypatch.setenv("OTPIPE_STACKED", "1")
    assert loop.seed_groups(demodice, [0, 1, 2]) == [[0, 1, 2]]
    monkeypatch.setenv("OTPIPE_STACKED", "0")
    assert loop.seed_groups(iql, [0, 1]) == [[0], [1]]
