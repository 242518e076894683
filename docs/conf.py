"""Sphinx configuration of the undulating_marl docs (``make docs``).

Sphinx with MyST (Markdown pages) and the Furo theme, as Gymnasium's and PettingZoo's
sites; autodoc gives the API reference from the docstrings. The build runs
with ``-W --keep-going -n``: a warning, a broken cross-reference or a missing page fails
it. ``_ext/um_docs.py`` writes the task pages, the arguments page and the pictures.
"""

from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, os.path.join(HERE, "_ext"))

import undulating_marl  # noqa: E402

project = "undulating_marl"
author = "the undulating_marl developers"
copyright = "2026, the undulating_marl developers"  # noqa: A001
release = undulating_marl.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.viewcode",
    "um_docs",
]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "_generated", "README.md"]
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence", "deflist"]

# The optional libraries' modules import them at the top; the API pages document them
# without needing them installed.
autodoc_mock_imports = ["ray", "benchmarl", "hydra", "omegaconf"]
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_inherit_docstrings = False  # the RL libraries' own docstrings are not ours to build
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}

# Types from outside the package (numpy, torch, gymnasium, ...) have no inventory offline
# (no intersphinx: the site builds without a network), so their names are not links.
nitpicky = True
nitpick_ignore_regex = [
    (r"py:.*", r"(np|numpy|torch|tensordict|torchrl|gymnasium|pettingzoo|ray|benchmarl|stable_baselines3|"
               r"typing|collections|abc|os|pathlib|numba|matplotlib|PIL|dataclasses|enum)(\..*)?"),
    (r"py:.*", r"(Any|Callable|Mapping|Sequence|Iterable|Iterator|ClassVar|Literal|ndarray|NDArray|"
               r"TensorDict|TensorDictBase|Tensor|Composite|EnvBase|ParallelEnv|AECEnv|VecEnv|Env|Space|Box|"
               r"Discrete|Figure|Axes|dtype|DTypeLike|ArrayLike|PathLike|optional|callable|array|array-like|"
               r"float|int|str|bool|dict|list|tuple|None|object|type)"),
    # a dataclass's generated __init__ keeps ``from __future__ import annotations``' strings
    (r"py:class", r"'.*"),
]

html_theme = "furo"
html_title = f"undulating_marl {release}"
html_static_path: list[str] = []
html_show_sourcelink = False
