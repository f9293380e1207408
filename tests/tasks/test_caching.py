"""Cache keys: inputs by content, and the code a step runs (its task's module and the library below)."""

from __future__ import annotations

import inspect
import shutil
from pathlib import Path

import pytest

from otpipe.io import path_digest
from tasks import caching
from tasks.caching import LibraryCode, Step


def a_step(dataset, k=1):
    return dataset, k


STEP = Step("a_step", ("otpipe.io",), inspect.signature(a_step))


def test_input_digest_follows_file_contents_not_paths(tmp_path):
    folder = tmp_path / "data"
    (folder / "sub").mkdir(parents=True)
    (folder / "sub" / "part.parquet").write_bytes(b"one")
    args = {"dataset": folder, "k": 1}
    first = STEP.digest(args)
    assert STEP.digest({"k": 1, "dataset": folder}) == first
    assert STEP.digest({"dataset": folder}) == first  # a default counts as if given
    assert STEP.digest({"dataset": Path(str(folder)), "k": 1}) == first

    (folder / ".prefect-result").write_text("ignored")  # hidden files (cache records) are not content
    assert STEP.digest(args) == first
    (folder / "sub" / "part.parquet").write_bytes(b"changed")
    assert STEP.digest(args) != first
    (folder / "sub" / "part.parquet").write_bytes(b"one")
    assert STEP.digest(args) == first  # content, not modification time
    (folder / "sub" / "part.parquet").rename(folder / "sub" / "other.parquet")
    assert STEP.digest(args) != first  # file names count too
    (folder / "sub" / "other.parquet").rename(folder / "sub" / "part.parquet")

    assert STEP.digest({"dataset": folder, "k": 2}) != first
    assert STEP.digest({"dataset": folder, "k": {"b": 1, "a": 2}}) == STEP.digest(
        {"dataset": folder, "k": {"a": 2, "b": 1}}
    )
    assert Step("other_step", STEP.code, STEP.signature).digest(args) != first


def test_configs_count_by_their_fields(tmp_path):
    from otpipe.labelling.label import Labeller

    a, b = Labeller.of("ot", {"epsilon": 0.02}), Labeller.of("ot", {"epsilon": 0.02})
    assert STEP.digest({"dataset": tmp_path, "k": a}) == STEP.digest({"dataset": tmp_path, "k": b})
    assert STEP.digest({"dataset": tmp_path, "k": a}) != STEP.digest(
        {"dataset": tmp_path, "k": Labeller.of("ot", {"epsilon": 0.03})}
    )


def test_paths_inside_lists_count_by_content_and_missing_ones_as_missing(tmp_path):
    files = [tmp_path / "a.parquet", tmp_path / "b.parquet"]
    for f in files:
        f.write_bytes(f.name.encode())
    first = STEP.digest({"dataset": files})
    files[1].write_bytes(b"something else")
    assert STEP.digest({"dataset": files}) != first
    assert path_digest(tmp_path / "nothing") == "missing"


def fake_package(root: Path) -> Path:
    """otpipe/{__init__, a (imports b inside a function), b, c, data/ (a package with a data file)}."""
    package = root / "otpipe"
    (package / "data").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("def f():\n    from otpipe import b\n    return b.g()\n")
    (package / "b.py").write_text("from .data import tables\n\ndef g():\n    return 1\n")
    (package / "c.py").write_text("import otpipe.a\n")
    (package / "data" / "__init__.py").write_text("")
    (package / "data" / "tables.py").write_text("")
    (package / "data" / "weights.bin").write_bytes(b"w")
    return package


def test_a_digest_covers_the_import_closure_and_nothing_else(tmp_path):
    package = fake_package(tmp_path)
    code = LibraryCode.read([package])
    assert code.closure(["otpipe.a"]) == {"otpipe", "otpipe.a", "otpipe.b", "otpipe.data", "otpipe.data.tables"}
    before = code.digest(["otpipe.a"])
    (package / "c.py").write_text("import otpipe.a  # edited\n")  # not imported by a
    assert LibraryCode.read([package]).digest(["otpipe.a"]) == before
    (package / "data" / "weights.bin").write_bytes(b"other weights")  # a data file of a package a uses
    assert LibraryCode.read([package]).digest(["otpipe.a"]) != before
    (package / "data" / "weights.bin").write_bytes(b"w")
    (package / "b.py").write_text("from .data import tables\n\ndef g():\n    return 2\n")  # imported inside a function
    assert LibraryCode.read([package]).digest(["otpipe.a"]) != before


def test_a_digest_covers_data_folders_inside_a_package(tmp_path):
    # The medium-replay snapshots live in policies/replay/<family>/, a folder, not a package.
    package = fake_package(tmp_path)
    (package / "data" / "replay" / "hopper").mkdir(parents=True)
    (package / "data" / "replay" / "hopper" / "step_1.bin").write_bytes(b"s")
    before = LibraryCode.read([package]).digest(["otpipe.a"])
    (package / "data" / "replay" / "hopper" / "step_1.bin").write_bytes(b"another snapshot")
    assert LibraryCode.read([package]).digest(["otpipe.a"]) != before
    assert caching.package_data(package) == []  # the data package is digested as its own
    assert caching.package_data(package / "data")[0] == package / "data" / "replay" / "hopper" / "step_1.bin"


def test_the_shipped_steps_are_keyed_by_the_closure_of_their_own_task_module():
    from tasks.datasets import prepare_dataset
    from tasks.labels import label_shard, merge_labels
    from tasks.training import evaluate_policy, train_policy

    for task in (prepare_dataset, label_shard, merge_labels, train_policy, evaluate_policy):
        assert task.fn.step.code == (task.fn.__module__,)
    code = caching.library_code()
    label = code.closure(["tasks.labels"])
    assert {
        "tasks.labels",
        "tasks.caching",
        "otpipe.labelling.sinkhorn.fast",
        "otpipe.labelling.ot",
        "otpipe.labelling.uds",
        "otpipe.labelling.oril",
    } <= label
    assert not {"otpipe.cli", "tasks.training", "otpipe.agents.train"} & label
    assert not any(name.startswith("flows") for name in code.modules)  # flows only order tasks
    train = code.closure(["tasks.training"])
    assert {"otpipe.agents.iql", "otpipe.agents.demodice", "otpipe.evaluation", "tasks.progress"} <= train
    assert "otpipe.labelling.sinkhorn.fast" not in train
    assert "otpipe.policies" in code.closure(["tasks.datasets"])  # the shipped weights


@pytest.fixture
def library_copy(tmp_path, monkeypatch):
    """The cache keys computed from a copy of the library and the tasks, which the test may edit."""
    copies = [tmp_path / "src" / "otpipe", tmp_path / "tasks"]
    for root, copy in zip(caching.CODE_ROOTS, copies):
        shutil.copytree(root, copy, ignore=shutil.ignore_patterns("__pycache__"))

    def reread():
        caching.code_digest.cache_clear()
        monkeypatch.setattr(caching, "library_code", lambda: LibraryCode.read(copies))

    reread()
    yield tmp_path, reread
    caching.code_digest.cache_clear()


def test_editing_a_solver_or_the_label_task_invalidates_labels_and_other_edits_hit_the_cache(
    prefect_harness, make_dataset, library_copy
):
    from prefect import flow

    from otpipe.labelling.label import Labeller
    from tasks.experts import select_experts
    from tasks.labels import label_shard

    root, reread = library_copy
    dataset = make_dataset(lengths=(6, 9, 5))
    experts = Path(select_experts.fn(dataset=dataset, top_k=1, demo=None, rank_by="return"))
    labeller = Labeller.of("ot", {"epsilon": 0.05})

    @flow
    def label_once():
        state = label_shard(dataset=dataset, shard=None, experts=experts, labeller=labeller, return_state=True)
        return state.name, state.result()

    first_state, first = label_once()
    assert first_state == "Completed"
    assert label_once() == ("Cached", first)  # nothing edited: a hit

    def edit(relative: str) -> None:
        file = root / relative
        file.write_text(file.read_text() + "\n# edited\n")
        reread()

    edit("src/otpipe/cli.py")  # the command line is not what labels
    edit("tasks/training.py")  # nor is another task
    assert label_once() == ("Cached", first)

    edit("tasks/labels.py")  # the task itself
    state, again = label_once()
    assert state == "Completed" and again != first  # recomputed, into a folder of its own
    assert Path(first).is_dir() and Path(again).is_dir()

    edit("src/otpipe/labelling/sinkhorn/fast.py")  # the solver it runs
    state, third = label_once()
    assert state == "Completed" and third not in (first, again)
