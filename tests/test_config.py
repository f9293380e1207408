import pytest

from otpipe.config import apply_overrides, load_config


def test_quickstart_config_loads_and_overrides_apply():
    cfg = load_config("conf/quickstart.yaml", {"steps": 7, "dataset.transitions": 123})
    assert cfg.steps == 7 and cfg.dataset.transitions == 123
    assert [m.name for m in cfg.methods] == ["iql+ot", "iql+true"]
    assert cfg.labeller_params(cfg.methods[0])["epsilon"] == 0.01


def test_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ndataset: {make: hopper-medium, path: also}\n")
    with pytest.raises(ValueError, match="(?s)bad.yaml.*exactly one of"):
        load_config(bad)
    bad.write_text("name: x\ndataset: {make: hopper-medium}\nstepz: 3\n")
    with pytest.raises(ValueError, match="stepz"):
        load_config(bad)
    with pytest.raises(FileNotFoundError, match="missing.yaml"):
        load_config(tmp_path / "missing.yaml")


def test_override_into_a_scalar_is_refused():
    with pytest.raises(ValueError, match="not a mapping"):
        apply_overrides({"steps": 3}, {"steps.x": 1})


def test_every_shipped_config_loads_and_pairs_labellers_with_learners_that_read_them():
    from pathlib import Path

    from otpipe.agents.train import check_labeller
    from otpipe.config import NO_LABELS

    configs = sorted(Path("conf").glob("*.yaml"))
    assert configs
    for path in configs:
        cfg = load_config(path)
        for method in cfg.methods:
            check_labeller(method.learner, labelled=method.labeller != NO_LABELS)


def test_a_method_may_override_its_labellers_and_learners_params():
    cfg = load_config("conf/quickstart.yaml", {
        "learners": {"iql": {"expectile": 0.8, "temperature": 3.0}},
        "methods": [
            {"labeller": "seabo"},
            {"labeller": "seabo", "variant": "tuned", "labeller_params": {"alpha": 10.0}, "learner_params": {"reward_scaling": "none", "expectile": 0.7}},
        ],
    })
    plain, tuned = cfg.methods
    assert (plain.name, tuned.name) == ("iql+seabo", "iql+seabo@tuned")
    assert cfg.learner_params(plain) == {"expectile": 0.8, "temperature": 3.0}
    assert cfg.learner_params(tuned) == {"expectile": 0.7, "temperature": 3.0, "reward_scaling": "none"}
    assert cfg.labeller_params(plain) == {"alpha": 1.0, "beta": 0.5}
    assert cfg.labeller_params(tuned) == {"alpha": 10.0, "beta": 0.5}


@pytest.mark.parametrize("methods, problem", [
    ([{"labeller": "ot"}, {"labeller": "ot", "learner": "iql"}], "more than once"),
    ([{"labeller": "ot", "variant": "a b"}], "variant"),
])
def test_method_names_are_unique_and_plain(methods, problem):
    with pytest.raises(ValueError, match=problem):
        load_config("conf/quickstart.yaml", {"methods": methods})
