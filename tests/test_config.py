import pytest

from otpipe.config import apply_overrides, load_config


def test_quickstart_config_loads_and_overrides_apply():
    cfg = load_config("conf/quickstart.yaml", {"steps": 7, "dataset.transitions": 123})
    assert cfg.steps == 7 and cfg.dataset.transitions == 123
    assert [m.name for m in cfg.methods] == ["iql+ot", "iql+true"]
    assert cfg.resolved()[0].labeller_config.epsilon == 0.01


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
    from otpipe.config import NO_LABELS, load_grid

    configs = sorted(p for p in Path("conf").glob("*.yaml") if not p.name.startswith("grid-"))
    assert configs
    pipelines = [load_config(path) for path in configs]
    grids = sorted(Path("conf").glob("grid-*.yaml"))
    assert grids
    pipelines += [cfg for path in grids for _, cfg in load_grid(path).cells()]
    for cfg in pipelines:
        for method in cfg.methods:
            check_labeller(method.learner, labelled=method.labeller != NO_LABELS)


def test_a_method_may_override_its_labellers_and_learners_params():
    cfg = load_config(
        "conf/quickstart.yaml",
        {
            "learners": {"iql": {"expectile": 0.8, "temperature": 3.0}},
            "methods": [
                {"labeller": "seabo"},
                {
                    "labeller": "seabo",
                    "variant": "tuned",
                    "labeller_params": {"alpha": 10.0},
                    "learner_params": {"reward_scaling": "none", "expectile": 0.7},
                },
            ],
        },
    )
    plain, tuned = cfg.methods
    assert (plain.name, tuned.name) == ("iql+seabo", "iql+seabo@tuned")
    assert cfg.learner_params(plain) == {"expectile": 0.8, "temperature": 3.0}
    assert cfg.learner_params(tuned) == {"expectile": 0.7, "temperature": 3.0, "reward_scaling": "none"}
    assert cfg.labeller_params(plain) == {"alpha": 1.0, "beta": 0.5}
    assert cfg.labeller_params(tuned) == {"alpha": 10.0, "beta": 0.5}


@pytest.mark.parametrize(
    "methods, problem",
    [
        ([{"labeller": "ot"}, {"labeller": "ot", "learner": "iql"}], "more than once"),
        ([{"labeller": "ot", "variant": "a b"}], "variant"),
    ],
)
def test_method_names_are_unique_and_plain(methods, problem):
    with pytest.raises(ValueError, match=problem):
        load_config("conf/quickstart.yaml", {"methods": methods})


def test_every_method_is_resolved_into_typed_configs_at_load():
    from otpipe.agents.iql import IQLConfig
    from otpipe.labelling.ot import OTConfig

    cfg = load_config(
        "conf/quickstart.yaml",
        {
            "steps": 500,
            "methods": [
                {"labeller": "ot"},
                {"labeller": "ot", "variant": "k10", "experts": {"top_k": 10}, "labeller_params": {"alpha": 1.0}},
                {"labeller": "none", "learner": "bc"},
            ],
        },
    )
    ot, ot10, bc = cfg.resolved()
    assert isinstance(ot.labeller_config, OTConfig) and ot.labeller_config.epsilon == 0.01
    assert (ot10.labeller_config.alpha, ot10.experts.top_k, ot.experts.top_k) == (1.0, 10, 1)  # experts per method
    assert isinstance(ot.learner_config, IQLConfig) and ot.learner_config.max_steps == 500  # the run's schedule
    assert bc.labeller_config is None and not bc.labelled


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"labellers.ot.epsilonn": 0.1}, r"methods\[0\] \(iql\+ot\): labellers.ot.epsilonn: unknown parameter"),
        ({"labellers.ot.epsilon": "abc"}, r"labellers.ot.epsilon: Input should be a valid number.*'abc'"),
        ({"learners.iql.expectile": [1]}, r"learners.iql.expectile"),
        ({"labellers.sinkhorn": {}}, r"labellers.sinkhorn: unknown"),
        ({"methods": [{"labeller": "otr"}]}, r"labeller: unknown 'otr'"),
        ({"methods": []}, r"methods"),
        ({"seeds": []}, r"seeds"),
        ({"seeds": [0, 0]}, r"repeats a seed"),
        ({"steps": -5}, r"steps"),
        ({"steps": "abc"}, r"steps"),
        ({"episodes_per_shard": 0}, r"episodes_per_shard"),
        ({"evaluation.episodes": 0}, r"evaluation.episodes"),
        ({"relabel.method": "iql+nothing"}, r"relabel.method: no method 'iql\+nothing'"),
        ({"experts.top_k": 0}, r"experts.top_k"),
    ],
)
def test_a_bad_config_fails_at_load_in_one_line_naming_the_key(overrides, message):
    with pytest.raises(ValueError, match=message) as err:
        load_config("conf/quickstart.yaml", overrides)
    assert "\n" not in str(err.value) and str(err.value).startswith("conf/quickstart.yaml: ")


def test_assignments_are_yaml_values():
    from otpipe.params import parse_assignments

    assert parse_assignments(
        ["cost=cosine", "epsilon=0.02", "threshold=null", "hidden=[64, 64]", "name=", "a.b=x=y"]
    ) == {"cost": "cosine", "epsilon": 0.02, "threshold": None, "hidden": [64, 64], "name": "", "a.b": "x=y"}
    with pytest.raises(ValueError, match="--set steps: expected KEY=VALUE|--set 'steps': expected KEY=VALUE"):
        parse_assignments(["steps"])
    with pytest.raises(ValueError, match="--param hidden: cannot parse"):
        parse_assignments(["hidden=[1, 2"], "--param")


def test_checking_a_config_imports_no_numerical_library():
    """`otpipe run` refuses a bad param in about a second: the configs it checks against
    (`agents.configs`, `labelling.configs`) import neither JAX nor what builds on it."""
    import subprocess
    import sys

    from tests.helpers import REPO_ROOT

    code = (
        "import sys; from otpipe.config import load_config; "
        "load_config('conf/quickstart.yaml').resolved(); "
        "print(sorted(m for m in ('jax', 'flax', 'optax', 'ott', 'scipy', 'mujoco') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("grid", ["conf/grid-cpu.yaml", "conf/grid-paper.yaml"])
def test_the_shipped_grids_give_their_antmaze_rows_the_familys_settings_and_locomotion_the_papers(grid):
    from otpipe.config import load_grid

    cells = {spec.name: cfg for spec, cfg in load_grid(grid).cells()}
    for name in ("antmaze-umaze", "antmaze-medium-play"):
        cfg = cells[name]
        methods = {m.name: m for m in cfg.resolved()}
        paper = ["iql+ot", "iql+ot@10demos", "iql+true"]
        # temperature 1, not the papers'
        extra = ["iql+ot@t1", "iql+ot@10demos-t1", "iql+true@t1"] if grid == "conf/grid-cpu.yaml" else []
        assert sorted(methods) == sorted(paper + extra) and cfg.evaluation.episodes == 100
        for name in extra:
            config = methods[name].learner_config
            assert (config.temperature, config.expectile) == (1.0, 0.9)
            assert methods[name].experts.top_k == (10 if "10demos" in name else 1)
        ot = methods["iql+ot"]
        assert (ot.labeller_config.alpha, ot.labeller_config.beta, ot.labeller_config.divide_by_dim) == (
            5.0,
            1.0,
            False,
        )
        assert (methods["iql+true"].learner_config.expectile, ot.learner_config.reward_bias) == (0.9, -2.0)
    ot = {m.name: m for m in cells["hopper-medium"].resolved()}["iql+ot"]
    assert (ot.labeller_config.alpha, ot.labeller_config.beta, ot.labeller_config.divide_by_dim) == (5.0, 5.0, True)
    # ORIL as published in the tables; its nnPU variant an optional row, on the grid's other ORIL settings
    optional = {spec.name: cfg for spec, cfg in load_grid(grid, {"include_optional": True}).cells()}
    oril = {m.name: m.labeller_config for m in optional["hopper-medium"].resolved() if m.labeller == "oril"}
    assert (oril["iql+oril"].non_negative, oril["iql+oril@nnpu"].non_negative) == (False, True)
    assert oril["iql+oril@nnpu"].learning_rate == oril["iql+oril"].learning_rate == 1e-4
    # BC on all of the data beside 10% BC: the same learner, keeping every episode
    bc = {m.name: m.learner_config for m in optional["hopper-medium"].resolved() if m.learner == "bc10"}
    assert (bc["bc10+none"].top_fraction, bc["bc10+none@all"].top_fraction) == (0.1, 1.0)
    # TD3+BC on centred OT labels beside the tables' uncentred ones, on the same labels
    td3bc = {m.name: m for m in optional["hopper-medium"].resolved() if m.learner == "td3bc"}
    centred, plain = td3bc["td3bc+ot@centred"], td3bc["td3bc+ot"]
    assert (plain.learner_config.centre_rewards, centred.learner_config.centre_rewards) == (False, True)
    assert centred.labeller_config == plain.labeller_config and centred.experts == plain.experts


def test_a_grid_part_can_run_some_of_its_rows_methods():
    from otpipe.config import load_grid

    full = {spec.name: cfg for spec, cfg in load_grid("conf/grid-cpu.yaml").cells()}
    # One method on the row that lacks it: the same resolved method the whole row gives it.
    ((spec, part),) = load_grid(
        "conf/grid-cpu.yaml", {"only": ["antmaze-umaze"], "only_methods": ["iql+ot@10demos-t1"]}
    ).cells()
    assert spec.name == "antmaze-umaze" and [m.name for m in part.resolved()] == ["iql+ot@10demos-t1"]
    assert part.resolved()[0] == full["antmaze-umaze"].method("iql+ot@10demos-t1")
    assert (part.steps, part.seeds, part.evaluation) == (
        full["antmaze-umaze"].steps,
        full["antmaze-umaze"].seeds,
        full["antmaze-umaze"].evaluation,
    )
    # Without `only`: every row that has the method, and no other row.
    rows = load_grid("conf/grid-cpu.yaml", {"only_methods": ["iql+ot@t1"]}).cells()
    assert {spec.name: [m.name for m in cfg.resolved()] for spec, cfg in rows} == {
        "antmaze-umaze": ["iql+ot@t1"],
        "antmaze-medium-play": ["iql+ot@t1"],
    }
    rows = load_grid("conf/grid-cpu.yaml", {"only_methods": ["demodice+none", "iql+ot@t1"]}).cells()
    names = {spec.name: [m.name for m in cfg.resolved()] for spec, cfg in rows}
    assert names["hopper-medium"] == ["demodice+none"] and names["antmaze-umaze"] == ["iql+ot@t1"]
    assert names.keys() == full.keys()  # DemoDICE on every locomotion row
    with pytest.raises(ValueError, match=r"only_methods: 'demodice\+none' is a method of none of the datasets"):
        load_grid("conf/grid-cpu.yaml", {"only": ["antmaze-umaze"], "only_methods": ["demodice+none"]})
