"""A stop request (Ctrl-C, SIGTERM) ends the long loops: a training that runs in a worker
thread, as a Prefect task's does, at a checkpoint the same call resumes from, a
dataset's generation and a labelling, with nothing written."""

from __future__ import annotations

import os
import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from otpipe import stopping
from otpipe.agents import loop
from otpipe.data.generate import make_dataset
from otpipe.labelling.label import label_dataset
from tests.helpers import losses, random_data, tiny_learner


@pytest.fixture
def handlers():
    """The process's own signal handlers back, and no stop request left, after the test."""
    saved = {signum: signal.getsignal(signum) for signum in stopping.SIGNALS}
    yield
    for signum, handler in saved.items():
        signal.signal(signum, handler)
    stopping.clear()


def leaves(state) -> list[np.ndarray]:
    import jax

    return [np.asarray(x) for x in jax.tree_util.tree_leaves(state)]


def test_ctrl_c_stops_a_training_in_a_thread_at_a_checkpoint_the_same_call_resumes(tmp_path, handlers):
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers are set in the main thread only")
    learner, data = tiny_learner(), random_data()
    dirs = {seed: tmp_path / f"seed{seed}" for seed in (0, 5)}
    kwargs = dict(seeds=[0, 5], log_every=10, checkpoint_every=10**6, checkpoint_dirs=dirs)
    stopping.on_signals()
    stopping.on_signals()  # once: a second call does not chain the handler to itself
    assert all(getattr(signal.getsignal(s), "otpipe_stop", False) for s in stopping.SIGNALS)
    assert signal.getsignal(signal.SIGINT).__closure__  # chained to the handler before it

    trainer: list[int] = []
    running = threading.Event()

    def log(_):
        trainer[:] = [threading.get_ident()]
        running.set()

    with ThreadPoolExecutor(1) as pool:
        # a billion updates: only the stop request ends this training
        future = pool.submit(loop.train_stack, learner, data, 10**9, on_log=log, **kwargs)
        assert running.wait(120)
        # Ctrl-C as the kernel may deliver it: to a thread other than the main one, while
        # the main thread waits on a lock (a flow waiting for its trainings) and so cannot
        # run Python's handler until the training ends.
        with pytest.raises(KeyboardInterrupt):  # the main thread is interrupted as before,
            signal.pthread_kill(trainer[0], signal.SIGINT)
            future.result(timeout=120)
        assert stopping.requested()
        # and the training stops at its next chunk, once its checkpoints are saved: the
        # interrupt can reach the main thread before that (seen under load), so wait for it
        with pytest.raises(stopping.Stopped, match=r"iql seeds 0,5 at step [\d,]+ of 1,000,000,000; checkpoints saved"):
            future.result(timeout=120)
    # Both seeds saved at the step the training reached (no periodic checkpoint was due).
    stopped = {seed: [step for step, _ in loop.checkpoints(d)] for seed, d in dirs.items()}
    ((at,),) = set(map(tuple, stopped.values()))
    assert at > 0 and at % 10 == 0

    stopping.clear()
    resumed = loop.train_stack(learner, data, at + 20, **kwargs)
    whole = loop.train_stack(learner, data, at + 20, seeds=[0, 5], log_every=10)
    assert resumed.resumed_at == at
    for seed in (0, 5):
        for mine, theirs in zip(leaves(resumed.states[seed]), leaves(whole.states[seed]), strict=True):
            np.testing.assert_array_equal(mine, theirs)
        assert losses(resumed.histories[seed]) == losses(whole.histories[seed])


def test_sigterm_stops_the_loops_and_ends_the_process_with_its_status(handlers):
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers are set in the main thread only")
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # what a process starts with
    stopping.on_signals()
    with pytest.raises(SystemExit) as ended:  # not the default's instant death: the loops get to save
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(60)
    assert ended.value.code == 128 + signal.SIGTERM and stopping.requested()
    with pytest.raises(stopping.Stopped, match="x: stopped \\(SIGTERM received\\)"):
        stopping.check("x")


def test_a_stop_request_ends_a_datasets_generation_with_nothing_written(tmp_path, handlers):
    stopping.request("a test")
    with pytest.raises(stopping.Stopped, match=r"generating Hopper-v5, 1,000 of 3,000 transitions \(nothing written\)"):
        make_dataset("hopper-random", tmp_path / "d", transitions=3000)
    assert list(tmp_path.iterdir()) == []
    stopping.clear()
    assert make_dataset("hopper-random", tmp_path / "d", transitions=3000).meta.transitions == 3000


def test_a_stop_request_ends_a_labelling_before_its_next_shard_with_nothing_written(tmp_path, handlers):
    source = make_dataset("hopper-random", tmp_path / "d", transitions=300, episodes_per_shard=5).path
    shards = []

    def stop_after_the_first(done, total):
        shards.append((done, total))
        stopping.request("a test")

    with pytest.raises(stopping.Stopped, match=r"labelling .*part-00001.*\(seabo, nothing written\)"):
        label_dataset(source, tmp_path / "labelled", method="seabo", experts=1, on_shard=stop_after_the_first)
    assert shards[0][0] == 1 and shards[0][1] > 1  # stopped between shards, not after the last
    assert not (tmp_path / "labelled").exists()
    stopping.clear()
    assert label_dataset(source, tmp_path / "labelled", method="seabo", experts=1).meta.labeller["method"] == "seabo"
