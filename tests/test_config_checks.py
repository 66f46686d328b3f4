"""The composed config's own checks (config/schema.py): unknown keys, switches, ranges."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torch_demoopt.config import register_configs
from torch_demoopt.config.schema import (
    check_choices,
    check_group_choices,
    check_known_keys,
    short_dirname,
)
from torch_demoopt.errors import UserInputError

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def _compose(overrides, name="config"):
    register_configs()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(name, overrides=overrides)


@pytest.mark.parametrize(
    "override, key",
    [
        ("+optimizer.Bb=5", "optimizer.Bb"),
        ("+sed=5", "sed"),
        ("+task.regularization.strenght=0.2", "task.regularization.strenght"),
        ("+robot.goal_wieght=1", "robot.goal_wieght"),
    ],
)
def test_an_appended_key_that_the_schema_lacks_is_an_error(override, key):
    cfg = _compose([override])
    with pytest.raises(UserInputError, match=key.replace(".", r"\.") + " is not a config key"):
        check_known_keys(cfg)


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["task=letter"],
        ["robot=kuka_iiwa14", "space=joint"],
        ["+experiment=fig_3_16_letter_windows"],
        ["scene=from_point_cloud", "scene.path=x.ply"],
    ],
)
def test_the_shipped_configs_have_only_known_keys(overrides):
    check_known_keys(_compose(overrides))


def test_online_config_keys_are_checked_too():
    check_known_keys(_compose([], "online"))
    with pytest.raises(UserInputError, match=r"online\.budgt"):
        check_known_keys(_compose(["+online.budgt=1"], "online"))


def _conf(overrides):
    return OmegaConf.to_object(_compose(overrides))


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["seed=-1"], "seed=-1"),
        (["seed=99999999999999999999"], "seed="),
        (["warm_start.samples=0"], "warm_start.samples=0"),
        (["window.consensus=foo"], r"\['auto', 'average', 'global'\]"),
    ],
)
def test_check_choices_rejects_bad_switches_and_ranges(overrides, match):
    with pytest.raises(UserInputError, match=match):
        check_choices(_conf(overrides))


@pytest.mark.parametrize(
    "overrides, expected",
    [
        ([], "average"),
        (["robot=kuka_iiwa14", "space=joint"], "global"),
        # independent windows have no consensus step: auto must not pick `global`, which
        # optimize() refuses without coupled windows
        (["robot=kuka_iiwa14", "space=joint", "window.coupled=false"], "average"),
    ],
)
def test_auto_consensus_resolves_by_space_and_coupling(overrides, expected):
    conf = _conf(overrides)
    check_choices(conf)
    assert conf.window.consensus == expected


def test_sweep_folder_names_stay_short_and_distinct():
    short = "optimizer.B=1,window.size=3"
    assert short_dirname(short) == short
    long_a = "scene.obstacles=[" + ",".join(["{kind:circle,center:[-20,5],radius:3}"] * 6) + "]"
    long_b = long_a.replace("radius:3}]", "radius:4}]")
    a, b = short_dirname(long_a), short_dirname(long_b)
    assert len(a) == len(b) == 200 and a != b and a.startswith("scene.obstacles=[")
    assert len(short_dirname("x=" + "é" * 300).encode()) <= 200  # bytes, not characters
    assert short_dirname("scene.path=/data/scan.ply") == "scene.path=_data_scan.ply"


def test_a_group_may_not_select_its_schema_node():
    check_group_choices({"task": "letter", "scene": "pick_place_d", "hydra/launcher": "basic"})
    with pytest.raises(UserInputError, match=r"task=base_task is the schema .* task=letter"):
        check_group_choices({"task": "base_task"})
    with pytest.raises(UserInputError, match="scene=base_scene"):
        check_group_choices({"task": "letter", "scene": "base_scene"})
