"""Every field of the public config dataclasses is documented where it is declared."""

import ast
import inspect

import pytest

from undulating_marl.baselines.controller import ControllerConfig
from undulating_marl.core.robot import RobotConfig, SimConfig
from undulating_marl.core.task import TaskConfig
from undulating_marl.core.world import EnvConfig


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
