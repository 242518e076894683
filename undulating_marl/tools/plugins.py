"""Your own code on the command line: ``--import`` for the training scripts and the evaluation.

A reward term (``@reward_term``), a terrain kind (``@terrain_kind``) or a robot model
(``@robot_model``) written in your own module registers itself when the module is
imported. The command-line entry points (``baselines/train_ppo.py``, ``baselines/train_mappo_torchrl.py``,
``baselines/train_rllib.py``, ``undulating-marl evaluate``) take ``--import X``, repeatable,
before they build an env: ``X`` is a module name on ``sys.path`` (``mypkg.terms``) or the
path of a ``.py`` file (``./my_terms.py``). A run records its imports in ``config.json``,
so that the command that evaluates it can name them again.

Importing a module runs its code: name only your own files.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from collections.abc import Sequence
from types import ModuleType

__all__ = ["import_plugins", "add_import_argument"]


def _import_one(spec: str) -> ModuleType:
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"--import expects a module name or the path of a .py file, got {spec!r}")
    spec = spec.strip()
    if spec.endswith(".py") or os.sep in spec or (os.altsep and os.altsep in spec):
        path = os.path.abspath(spec)
        if not os.path.isfile(path):
            raise ValueError(f"--import {spec!r}: no such file")
        if not path.endswith(".py"):
            raise ValueError(f"--import {spec!r}: a file to import must end in .py")
        name = "undulating_marl_user_" + os.path.splitext(os.path.basename(path))[0]
        if name in sys.modules and getattr(sys.modules[name], "__file__", None) == path:
            return sys.modules[name]
        loader_spec = importlib.util.spec_from_file_location(name, path)
        if loader_spec is None or loader_spec.loader is None:  # pragma: no cover - .py files always have one
            raise ValueError(f"--import {spec!r}: not an importable Python file")
        module = importlib.util.module_from_spec(loader_spec)
        sys.modules[name] = module
        try:
            loader_spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
        return module
    try:
        return importlib.import_module(spec)
    except ModuleNotFoundError as exc:
        if exc.name and spec.startswith(exc.name):
            raise ValueError(f"--import {spec!r}: no module of that name on sys.path (give a module name, or the "
                             "path of a .py file such as ./my_terms.py)") from exc
        raise


def import_plugins(specs: Sequence[str] | None) -> list[str]:
    """Import each of ``specs`` (module names or ``.py`` paths), in order; returns their
    module names. ``ValueError`` naming the one that is neither."""
    if specs is None:
        return []
    if isinstance(specs, str):
        specs = [specs]
    return [_import_one(s).__name__ for s in specs]


def add_import_argument(parser) -> None:  # type: ignore[no-untyped-def]
    """``--import MODULE_OR_FILE`` (repeatable) on an argparse parser, into ``args.imports``."""
    parser.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE_OR_FILE",
                        help="import your own module first (a module name or a .py path; repeatable): where your "
                             "reward terms, terrain kinds or robot models register themselves")
