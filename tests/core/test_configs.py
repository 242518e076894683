"""Every field of the public config dataclasses is documented where it is declared."""

import ast
import inspect

import pytest

from undulating_marl.core.robot import RobotConfig, SimConfig
from undulating_marl.core.task import TaskConfig
from undulating_marl.core.world import EnvConfig
from undulating_marl.policies.controller import ControllerConfig


def _undocumented(cls: type) -> list[str]:
    body = ast.parse(inspect.getsource(cls)).body[0].body
    out = []
    for i, node in enumerate(body):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            nxt = body[i + 1] if i + 1 < len(body) else None
            if not (isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)):
                out.append(node.target.id)
    return out


@pytest.mark.parametrize("cls", [EnvConfig, RobotConfig, SimConfig, TaskConfig, ControllerConfig],
                         ids=lambda c: c.__name__)
def test_every_field_has_its_docstring(cls):
    assert _undocumented(cls) == []


def test_env_config_nests_the_sim_task_and_robot_configs_instead_of_copying_their_fields():
    import dataclasses

    own = {f.name for f in dataclasses.fields(EnvConfig)}
    for cls in (SimConfig, TaskConfig, RobotConfig):
        copied = own & {f.name for f in dataclasses.fields(cls)} - {"kind"}
        assert copied == set(), f"EnvConfig re-declares {cls.__name__} fields {copied}"
    cfg = EnvConfig()
    assert isinstance(cfg.sim, SimConfig) and isinstance(cfg.task, TaskConfig) and isinstance(cfg.robot, RobotConfig)


def test_shorthands_set_the_nested_fields_and_equal_the_nested_form():
    from undulating_marl.core.world import SHORTHANDS

    flat = EnvConfig.from_settings({"dt": 0.6, "substeps": 2, "kind": "mission", "swap_neighbours": 3,
                                    "waypoints": [[10.0, 0.0], [0.0, 10.0]], "topple": "penalty"})
    nested = EnvConfig(sim={"dt": 0.6, "substeps": 2},
                       task=TaskConfig(kind="mission", swap_neighbours=3, waypoints=[[10.0, 0.0], [0.0, 10.0]]),
                       topple="penalty")
    assert flat.sim == nested.sim == SimConfig(dt=0.6, substeps=2, freeze_toppled=False)
    assert flat.task.kind == nested.task.kind == "mission" and flat.task.swap_neighbours == 3
    assert (flat.task.waypoints == nested.task.waypoints).all()
    # every shorthand names a real field of its nested config
    for key, owner in SHORTHANDS.items():
        assert key in {f.name for f in __import__("dataclasses").fields({"sim": SimConfig, "task": TaskConfig}[owner])}
    # a shorthand on top of a nested config object replaces that field
    assert EnvConfig.from_settings({"sim": SimConfig(dt=2.0), "substeps": 3}).sim == SimConfig(dt=2.0, substeps=3)


def test_bad_nested_settings_are_named():
    with pytest.raises(ValueError, match=r"\['dt'\] given both as shorthand and in sim"):
        EnvConfig.from_settings({"dt": 0.6, "sim": {"dt": 1.0}})
    with pytest.raises(ValueError, match="unknown EnvConfig setting.*'dtt'.*accepted.*'dt'"):
        EnvConfig.from_settings({"dtt": 0.6})
    with pytest.raises(ValueError, match="unknown SimConfig setting"):
        EnvConfig(sim={"step": 1.0})
    with pytest.raises(ValueError, match="task='patrol' is not a task kind"):
        EnvConfig(task="patrol")
    with pytest.raises(ValueError, match="TaskConfig.kind"):
        EnvConfig.from_settings({"kind": "patrol"})
    with pytest.raises(ValueError, match="EnvConfig.task must be a TaskConfig"):
        EnvConfig(task=3)
    with pytest.raises(ValueError, match="SimConfig.dt"):
        EnvConfig.from_settings({"dt": -1.0})


def test_sim_freeze_toppled_follows_topple():
    assert EnvConfig(topple="terminate", sim=SimConfig(freeze_toppled=False)).sim.freeze_toppled is True
    assert EnvConfig(topple="penalty").sim.freeze_toppled is False


@pytest.mark.parametrize("value", ["0.5", " 1 ", True, None, [0.5], 0.5 + 0j, 2**1100])
def test_bank_difficulty_is_checked_like_min_difficulty(value):
    """``difficulty`` went through float() first: "0.5" and True were taken, and None,
    [0.5], complex and 2**1100 raised raw TypeError/OverflowError."""
    import undulating_marl as um

    with pytest.raises(ValueError, match=r"terrain_params\['difficulty'\]"):
        um.parallel_env(terrain="train", terrain_params={"difficulty": value})


def test_huge_integers_are_refused_by_name_not_by_overflow():
    from undulating_marl.core.robots.ackermann import Ackermann
    from undulating_marl.core.terrain import TerracesTerrain

    with pytest.raises(ValueError, match="max_steer"):
        Ackermann(max_steer=2**2000)
    with pytest.raises(ValueError, match="step_length"):
        TerracesTerrain(step_length=2**2000)
