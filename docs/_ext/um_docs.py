"""Sphinx extension: the pages and pictures of the docs that come from the code.

At ``builder-inited`` it writes, into the source folder (both are git-ignored):

* ``tasks/index.md`` and ``tasks/<task>.md``: a page per task of
  :data:`undulating_marl.envs.tasks.TASKS`, with its GIF, its card, the observation table
  from the core's layout table (:mod:`undulating_marl.core.observations`), its reward
  terms and weights, its settings, its baseline tables (the task's section of
  ``benchmarks/BASELINES.md``, written by ``make benchmark``) and its version history;
* ``reference/arguments.md``: every setting of the config dataclasses, from their fields
  and the docstrings under them;

and, into ``_generated/`` (regenerated only when the package's sources change, see
:func:`source_stamp`):

* ``gifs/<task>.gif``: the task's scripted baseline on one frozen test field;
* ``paper/``: ``baselines/reproduce_paper.py --no-comparison``: the paper's figures and
  ``results.md``.

``python docs/_ext/um_docs.py`` runs the same generation outside Sphinx.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"

#: Frames of a task's GIF at most, and its side in pixels.
GIF_FRAMES = 60
GIF_SIZE = 360


# ----------------------------------------------------------------------------- helpers
def write_if_changed(path: Path, text: str) -> bool:
    """Write ``text`` to ``path`` unless it already holds it (Sphinx then keeps its cache)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists() and path.read_text() == text:
        return False
    path.write_text(text)
    return True


def source_stamp() -> str:
    """A hash of everything the generated pictures depend on: the package, the
    reproduction script and this file."""
    h = hashlib.sha256()
    files = sorted((ROOT / "undulating_marl").rglob("*.py")) + [ROOT / "baselines" / "reproduce_paper.py",
                                                               Path(__file__).resolve()]
    for f in files:
        h.update(str(f.relative_to(ROOT)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def md_escape(text: str) -> str:
    """Text safe inside a Markdown table cell."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, str):
        return repr(value)
    return md_escape(repr(value))


# ----------------------------------------------------------------------------- configs
def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of dataclass ``cls`` (Sphinx's own source analysis)."""
    from sphinx.pycode import ModuleAnalyzer

    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        analyzer = ModuleAnalyzer.for_module(klass.__module__)
        for (scope, name), lines in analyzer.find_attr_docs().items():
            if scope == klass.__qualname__:
                docs[name] = " ".join(line.strip() for line in lines if line.strip())
    return docs


def rst_roles_to_md(text: str) -> str:
    """Turn the docstrings' reST markup into Markdown a table cell shows: ``x`` -> `x`,
    :class:`~a.b.C` -> `C`."""
    import re

    text = re.sub(r":\w+:`~?([^`<]*?)(?: <[^>]*>)?`", lambda m: "`" + m.group(1).split(".")[-1] + "`", text)
    return text.replace("``", "`")


def config_table(cls: type) -> str:
    """A Markdown table of a config dataclass: field, default, meaning."""
    docs = field_docs(cls)
    rows = ["| setting | default | meaning |", "|---|---|---|"]
    for f in dataclasses.fields(cls):
        if not f.init or f.name.startswith("_"):
            continue
        if f.default is not dataclasses.MISSING:
            default = _fmt(f.default)
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = _fmt(f.default_factory())  # type: ignore[misc]
        else:
            default = "(required)"
        doc = md_escape(rst_roles_to_md(docs.get(f.name, "")))
        rows.append(f"| `{f.name}` | `{default}` | {doc} |" if default != "(required)"
                    else f"| `{f.name}` | (required) | {doc} |")
    return "\n".join(rows)


def arguments_page() -> str:
    from undulating_marl.core.config import SHORTHANDS, EnvConfig
    from undulating_marl.core.rewards import RewardWeights
    from undulating_marl.core.robot import RobotConfig, SimConfig
    from undulating_marl.core.task import TaskConfig

    parts = [
        "# Arguments",
        "",
        "Every keyword of every entry point (`parallel_env`, `FormationVecEnv`, `SB3VecEnv`, "
        "`gymnasium.make`, `FormationTorchRLEnv`, a BenchMARL task's `settings`) is a field of "
        "{class}`~undulating_marl.core.config.EnvConfig` or a shorthand for a field of one of the "
        "configs nested in it. A misspelled name or a value out of range raises `ValueError` "
        "naming it. This page is generated from the dataclasses and the docstrings under their "
        "fields, so it is what the code takes.",
        "",
        "## `EnvConfig`",
        "",
        config_table(EnvConfig),
        "",
        "## Shorthands",
        "",
        "A shorthand keyword sets one field of a nested config: `dt=0.6` is `sim={\"dt\": 0.6}`.",
        "",
        "| keyword | sets |",
        "|---|---|",
    ]
    for key, target in sorted(SHORTHANDS.items()):
        parts.append(f"| `{key}` | `{md_escape(target if isinstance(target, str) else '.'.join(target))}` |")
    for title, cls, how in (
        ("`TaskConfig` (`task=`)", TaskConfig, "`task={...}` or its shorthands"),
        ("`SimConfig` (`sim=`)", SimConfig, "`sim={...}` or its shorthands"),
        ("`RobotConfig` (`robot=`)", RobotConfig, "`robot={...}`"),
        ("`RewardWeights` (`reward_weights=`)", RewardWeights, "`reward_weights={...}`: a weight per term"),
    ):
        parts += ["", f"## {title}", "", f"Set with {how}.", "", config_table(cls)]
    return "\n".join(parts) + "\n"


# ----------------------------------------------------------------------------- tasks
def observation_table(cfg: Any) -> str:
    """The observation of one agent under ``cfg``, from the core's layout table."""
    from undulating_marl.core import observations

    lay = observations.layout(cfg.n_neighbours, cfg.heightmap_patch, cfg.observed_slots, cfg.observes_role)
    rows = ["| entries | part | low | high | meaning |", "|---|---|---:|---:|---|"]
    for name, (sl, field) in lay.items():
        if sl.stop == sl.start:
            continue
        idx = f"{sl.start}" if sl.stop - sl.start == 1 else f"{sl.start}-{sl.stop - 1}"
        rows.append(f"| {idx} | `{name}` | {field.low:.4g} | {field.high:.4g} | {md_escape(field.meaning)} |")
    return "\n".join(rows)


def baseline_section(name: str, baselines_md: Path) -> str:
    """The tables of task ``name``'s section of ``BASELINES.md``, its card left out (the
    page has its own), or a line saying the file has none."""
    if not baselines_md.exists():
        return "No baseline results yet: `make benchmark` writes them.\n"
    text = baselines_md.read_text()
    head = f"## `{name}` "
    start = text.find(head)
    if start < 0:
        return f"`benchmarks/BASELINES.md` has no section for `{name}` yet: `make benchmark` writes it.\n"
    end = text.find("\n## ", start + len(head))
    body = text[start:end if end >= 0 else len(text)].split("\n", 1)[1]
    blocks = body.strip().split("\n\n")
    kept = [b for b in blocks if not b.startswith("| | |")]  # the card
    # the file's own "Generated by ..." line, saying where the tables come from
    stamp = text.split("\n\n", 2)[1] if text.count("\n\n") >= 2 else ""
    if stamp:
        kept.insert(0, stamp.replace("Generated by", "From `benchmarks/BASELINES.md`, generated by", 1))
    return "\n\n".join(kept) + "\n"


def task_page(name: str) -> str:
    from undulating_marl.core.config import EnvConfig
    from undulating_marl.envs.tasks import TASKS, card, task_settings

    t = TASKS[name]
    cfg = EnvConfig.from_settings(task_settings(name, "train"))
    w = cfg.reward_weights.as_dict()
    settings = task_settings(name, "train")
    meta = gif_meta(name)
    lines = [
        f"# `{name}` ({t.level})",
        "",
        t.summary[0].upper() + t.summary[1:] + ".",
        "",
    ]
    if meta:
        lines += [f"![{name}: the scripted baseline {t.scripted}](../_generated/gifs/{name}.gif)", "",
                  f"*`{t.scripted}` on test field {meta['field']}, episode seed {meta['seed']}: "
                  f"{meta['steps']} steps, every {meta['every']}th drawn; "
                  f"{'solved' if meta['success'] else 'not solved'}. Triangles are robots, coloured by tilt "
                  "theta; crosses are their slots.*", ""]
    lines += [
        "## Card", "", card(name), "",
        "## Observation", "",
        f"Each agent observes a `Box({cfg.obs_size},)` float32 vector, egocentric and bounded "
        f"(`s` = `obs_scale` = {cfg.obs_scale:g} m); a centralised critic can use `state()`, "
        f"of size {cfg.state_size}. From {{mod}}`undulating_marl.core.observations`'s layout table:", "",
        observation_table(cfg), "",
        "## Action", "",
        "`Box(-1, 1, (2,))` per agent: forward speed and yaw rate as fractions of `v_max` and `omega_max` "
        "(`action_type=\"discrete\"`: `Discrete(9)`, three speeds by three yaw rates).", "",
        "## Reward", "",
        "The reward is the weighted sum of the terms in `info[agent][\"reward_terms\"]` "
        "(see [Rewards and wrappers](../rewards.md)):", "",
        "| term | weight |", "|---|---:|",
        *[f"| `{k}` | {v:g} |" for k, v in w.items()], "",
        "## Arguments", "",
        "The task's settings on the train split (`task_settings(\"" + name + "\", \"train\")`); every "
        "other setting keeps its default ([Arguments](../reference/arguments.md)):", "",
        "| setting | value |", "|---|---|",
        *[f"| `{k}` | `{_fmt(v)}` |" for k, v in settings.items()], "",
        "Build it with any entry point:", "",
        "```python",
        "from undulating_marl.envs.tasks import make_task, task_settings",
        "from undulating_marl.envs.vector import FormationVecEnv",
        "",
        f"env = make_task(\"{name}\", \"test\")                      # PettingZoo ParallelEnv",
        f"vec = FormationVecEnv(64, **task_settings(\"{name}\", \"train\"))  # 64 environments, one batch",
        "```", "",
        f"BenchMARL: `task=undulating_marl/{name}` ([BenchMARL tutorial](../tutorials/benchmarl.md)).", "",
        "## Baselines", "",
        baseline_section(name, ROOT / "benchmarks" / "BASELINES.md"),
        "## Version history", "",
        f"This release has `{t.id}`: report the task by that id ([Versions](../versioning.md)).", "",
        *[f"- {h}" for h in t.history], "",
    ]
    return "\n".join(lines)


def tasks_index() -> str:
    from undulating_marl.envs.tasks import LEVELS, PAPER_TASKS, TASKS

    rows = ["| task | id | level | agents | what the agents must do |", "|---|---|---|---|---|"]
    for t in TASKS.values():
        agents = "9 followers" if t.settings.get("controlled") == "followers" else "all 10"
        rows.append(f"| [`{t.name}`]({t.name}.md) | `{t.id}` | {t.level} | {agents} | {md_escape(t.summary)} |")
    paper = ["| task | id | agents | what the agents must do |", "|---|---|---|---|"]
    for t in PAPER_TASKS.values():
        agents = "9 followers" if t.settings.get("controlled") == "followers" else "all 10"
        paper.append(f"| `{t.name}` | `{t.id}` | {agents} | {md_escape(t.summary)} |")
    (easy, e), (medium, m), (hard, _) = LEVELS
    return "\n".join([
        "# Tasks", "",
        "The benchmark's tasks ({mod}`undulating_marl.envs.tasks`): each is trained on the `train` "
        "terrain split and evaluated on the frozen `test` fields of its difficulty range and on the 56 "
        "`real` DEM crops, which nothing is tuned on ([Terrain and splits](../environment.md)). "
        "A page per task: its GIF, card, observation table, reward, settings, baseline tables and "
        "version history.", "",
        *rows, "",
        f"Levels follow measured difficulty: the best learned baseline's mean success on the test fields at the "
        f"benchmark's budget ([Baselines](../baselines.md)) is at least {e:g} for `{easy}`, at least {m:g} for "
        f"`{medium}` and below that for `{hard}`. The scripted baselines solve every task with the privileged "
        "state, so `hard` means not yet solved by the learned baselines at that budget. A test checks the "
        "labels against the table's runs, and a level changes no task version.", "",
        "The paper's own settings are tasks in the same namespace, on the paper's default hills (one field; "
        "each seed draws the start poses), for the main job, the paper's reproduction and the shipped PPO "
        "model. They are not graded; `evaluate --task paper_gather` runs them on a seed set.", "",
        *paper, "",
        "```{toctree}", ":hidden:", "", *TASKS, "```", "",
    ])


# ----------------------------------------------------------------------------- pictures
def gif_meta(name: str) -> dict[str, Any] | None:
    path = DOCS / "_generated" / "gifs" / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def task_gif(name: str, out: Path) -> dict[str, Any]:
    """Draw the task's scripted baseline on a frozen test field into ``out/<name>.gif``
    (one palette for all frames, so that the GIF stores only what changes)."""
    import numpy as np
    from PIL import Image

    from undulating_marl.core.splits import split_bank
    from undulating_marl.envs.rendering import Renderer
    from undulating_marl.envs.tasks import TASKS, make_task
    from undulating_marl.policies import ScriptedPolicy

    t = TASKS[name]
    env = make_task(name, "test")
    pool = split_bank("test").pool(t.difficulty, t.min_difficulty)
    field = int(pool[len(pool) // 2])  # the middle of the task's difficulty range
    seed = 0
    obs, infos = env.reset(seed=seed, options={"field": field})
    policy = ScriptedPolicy(env, t.scripted)
    world = env.world
    steps = 0
    every = max(1, world.config.max_cycles // GIF_FRAMES)
    frames = []
    renderer = Renderer(world, size=GIF_SIZE, trail=20)
    frames.append(renderer.draw())
    success = False
    while env.agents:
        obs, rewards, terms, truncs, infos = env.step(policy(obs))
        steps += 1
        success = success or any(i["reward_terms"]["success"] > 0 for i in infos.values())
        if steps % every == 0:
            frames.append(renderer.draw())
    frames.append(renderer.draw())
    renderer.close()
    first = Image.fromarray(frames[0]).quantize(colors=128, dither=Image.Dither.NONE)
    imgs = [first] + [Image.fromarray(f).quantize(palette=first, dither=Image.Dither.NONE) for f in frames[1:]]
    out.mkdir(parents=True, exist_ok=True)
    imgs[0].save(out / f"{name}.gif", save_all=True, append_images=imgs[1:], duration=100, loop=0,
                 optimize=False)
    meta = {"task": name, "policy": t.scripted, "field": field, "seed": seed, "steps": steps, "every": every,
            "frames": len(imgs), "success": bool(success or np.all(world.measures()["phase"] == 2))}
    (out / f"{name}.json").write_text(json.dumps(meta, indent=1) + "\n")
    return meta


def paper_figures(out: Path) -> None:
    """``reproduce_paper.py --no-comparison`` into ``out`` (the figures and ``results.md``)."""
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    run = subprocess.run([sys.executable, str(ROOT / "baselines" / "reproduce_paper.py"), "--no-comparison",
                          "--out", str(out), "--overwrite"], env=env, cwd=ROOT, capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"reproduce_paper.py --no-comparison failed:\n{run.stderr[-3000:]}")


def pictures(force: bool = False, log: Any = print) -> None:
    """The GIFs and the paper's figures under ``docs/_generated``, redrawn when the
    sources changed since they were drawn (or ``force``)."""
    from undulating_marl.envs.tasks import TASKS

    gen = DOCS / "_generated"
    stamp_file = gen / "stamp"
    stamp = source_stamp()
    complete = all((gen / "gifs" / f"{n}.gif").exists() for n in TASKS) and (gen / "paper" / "results.md").exists()
    if not force and complete and stamp_file.exists() and stamp_file.read_text() == stamp:
        return
    log(f"um_docs: drawing the task GIFs and the paper's figures into {gen} (the sources changed)")
    for name in TASKS:
        task_gif(name, gen / "gifs")
    paper_figures(gen / "paper")
    stamp_file.write_text(stamp)


# ----------------------------------------------------------------------------- entry points
def generate(force_pictures: bool = False, log: Any = print) -> None:
    """Every generated page and picture."""
    from undulating_marl.envs.tasks import TASKS

    pictures(force_pictures, log)
    write_if_changed(DOCS / "tasks" / "index.md", tasks_index())
    for name in TASKS:
        write_if_changed(DOCS / "tasks" / f"{name}.md", task_page(name))
    write_if_changed(DOCS / "reference" / "arguments.md", arguments_page())


def _builder_inited(app: Any) -> None:
    from sphinx.util import logging

    generate(log=logging.getLogger(__name__).info)


def setup(app: Any) -> dict[str, Any]:
    app.connect("builder-inited", _builder_inited)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    generate(force_pictures="--force" in sys.argv)
