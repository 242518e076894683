"""Train PPO with parameter sharing on the formation task (Stable-Baselines3).

Every (environment, robot) pair is one SB3 slot of :class:`undulating_marl.envs.sb3.SB3VecEnv`,
so one MLP policy drives all robots from their own egocentric observations. One
readable file; every argument is documented where it is declared (``--help`` lists
them). Outputs, under ``--out``:

* ``config.json``: the exact arguments, env settings, seed and library versions;
* ``tb/``: TensorBoard logs (``tensorboard --logdir <out>/tb``);
* ``checkpoints/ppo_<steps>_steps.zip``: periodic checkpoints;
* ``final_model.zip``: the final model (the config travels with it in ``config.json``);
* ``learning_curve.csv`` / ``.png`` / ``.pdf``: per rollout, timesteps (robot-steps),
  the episodes that ended, their mean episode return, mean final formation error (mean
  follower distance to its slot, m) and success rate, and seconds; the figure shows
  success and return on the axes :mod:`undulating_marl.tools.curves` uses for every algorithm.

* ``timing.json``: timesteps trained, seconds, rate, and why training stopped
  (``completed``, ``time_budget`` or ``interrupted``).

A run folder is never mixed with another run: ``--out`` that already holds a run's files
is refused unless ``--resume`` continues that run or ``--overwrite`` deletes its files
first (only the files a run writes; nothing else in the folder). ``--resume`` must name
an existing checkpoint, checked before anything is written. ``--time-budget S`` stops
training after S seconds, and Ctrl-C stops it at the end of the current step (a second
Ctrl-C at once); either way the final model, the learning curve and the timing are
written.

Resume with ``--resume <checkpoint.zip>``: it continues the step count and appends to
the same TensorBoard run. Run ``python baselines/train_ppo.py --help``, or
``undulating-marl train ...``.

Loading a checkpoint unpickles it, which runs code it holds: resume only from files you
trust.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from typing import Any

import numpy as np


@dataclasses.dataclass
class Args:
    total_timesteps: int = dataclasses.field(default=5_000_000, metadata={
        "help": "SB3 timesteps (robot-steps) to train for; the default takes about 2 minutes on 2 CPU cores"})
    num_envs: int = dataclasses.field(default=32, metadata={
        "help": "environments stepped together; SB3 sees num_envs x controlled robots slots"})
    n_steps: int = dataclasses.field(default=64, metadata={"help": "rollout length per slot and update"})
    n_minibatches: int = dataclasses.field(default=4, metadata={
        "help": "minibatches per epoch; the minibatch is n_steps x slots / n_minibatches"})
    n_epochs: int = dataclasses.field(default=5, metadata={"help": "PPO epochs per update"})
    learning_rate: float = dataclasses.field(default=3e-4, metadata={"help": "Adam learning rate"})
    gamma: float = dataclasses.field(default=0.98, metadata={"help": "discount factor"})
    gae_lambda: float = dataclasses.field(default=0.95, metadata={"help": "GAE lambda"})
    clip_range: float = dataclasses.field(default=0.2, metadata={"help": "PPO clipping"})
    ent_coef: float = dataclasses.field(default=0.0, metadata={"help": "entropy bonus"})
    net_arch: str = dataclasses.field(default="64,64", metadata={
        "help": "hidden layer sizes of the policy and value MLPs, comma-separated"})
    seed: int = dataclasses.field(default=0, metadata={"help": "seeds PPO, torch and the env batch"})
    task: str = dataclasses.field(default="paper_gather", metadata={
        "help": "a task (undulating_marl.envs.tasks): a suite task on its train split (gather, gather_sparse, "
                "gather_alloc, gather_lead, gather_steep, mission_lead, mission_steep) or a paper task on the "
                "paper's field (paper_gather, paper_gather_lead, paper_mission)"})
    scenario: str = dataclasses.field(default="", metadata={
        "help": "deprecated (goes in 1.0): a former scenario, i.e. the paper task it is now (gathering = "
                "paper_gather, gathering_all = paper_gather_lead, mission = paper_mission)"})
    curriculum: str = dataclasses.field(default="", metadata={
        "help": "START,END: raise the terrain's difficulty linearly from START to END (in [0, 1]) over training, "
                "through the env's set_difficulty (a terrain split or bank, e.g. with --task); each environment's "
                "next reset draws a field at most that hard"})
    env: str = dataclasses.field(default="{}", metadata={
        "help": 'EnvConfig settings over the scenario\'s, as JSON, e.g. \'{"n_robots": 5}\''})
    imports: str = dataclasses.field(default="", metadata={
        "flag": "--import",
        "help": "import your own module first, where your reward terms, terrains or robot models register "
                "themselves: a module name or a .py path (repeatable; kept here comma-separated)"})
    out: str = dataclasses.field(default="runs/ppo", metadata={
        "help": "output folder; refused if it holds another run's files (see --resume, --overwrite)"})
    overwrite: bool = dataclasses.field(default=False, metadata={
        "help": "delete the files of the run already in --out (config, checkpoints, logs, curve, model) first"})
    checkpoint_every: int = dataclasses.field(default=500_000, metadata={"help": "timesteps between checkpoints"})
    resume: str = dataclasses.field(default="", metadata={
        "help": "checkpoint .zip to continue from (unpickled: resume only from files you trust)"})
    time_budget: float = dataclasses.field(default=0.0, metadata={
        "help": "stop training after this many seconds (0: no limit); the model, curve and timing are still "
                "written"})
    progress_bar: bool = dataclasses.field(default=True, metadata={"help": "show a progress bar"})
    wandb: str = dataclasses.field(default="", metadata={
        "help": "Weights & Biases project to log to (the TensorBoard logs, synced, and the config); empty: off. "
                "Needs the extra 'wandb'"})
    wandb_mode: str = dataclasses.field(default="online", metadata={
        "help": "W&B mode: online, offline (writes under --out/wandb, sync later with `wandb sync`) or disabled"})
    device: str = dataclasses.field(default="cpu", metadata={"help": "torch device"})


def parse_args(argv: list[str] | None = None) -> Args:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(Args):
        flag = f.metadata.get("flag", "--" + f.name.replace("_", "-"))
        if f.name == "imports":
            ap.add_argument(flag, dest="imports", action="append", default=[], metavar="MODULE_OR_FILE",
                            help=f.metadata["help"])
        elif f.type in (bool, "bool"):
            ap.add_argument(flag, default=f.default, action=argparse.BooleanOptionalAction, help=f.metadata["help"])
        else:
            typ = {"int": int, "float": float, "str": str}[f.type if isinstance(f.type, str) else f.type.__name__]
            ap.add_argument(flag, type=typ, default=f.default, help=f.metadata["help"])
    ap.epilog = "Warning: a checkpoint given to --resume is unpickled, which runs code it holds; use only files you trust."
    ns = ap.parse_args(argv)
    ns.imports = ",".join(ns.imports)
    if ns.scenario:  # deprecated: the task it names, recorded as --task in config.json
        from undulating_marl.envs.scenarios import scenario_task

        if ns.task != "paper_gather":
            raise ValueError("give --task or --scenario (deprecated), not both")
        ns.task = scenario_task(ns.scenario, "--scenario")
    args = Args(**vars(ns))
    import_user_modules(args)
    for name in ("total_timesteps", "num_envs", "n_steps", "n_minibatches", "n_epochs", "checkpoint_every"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.curriculum:
        curriculum_range(args.curriculum)
    if args.wandb_mode not in ("online", "offline", "disabled"):
        raise ValueError(f"--wandb-mode must be online, offline or disabled, got {args.wandb_mode!r}")
    if not (args.time_budget >= 0.0 and np.isfinite(args.time_budget)):
        raise ValueError(f"--time-budget must be >= 0 seconds, got {args.time_budget}")
    if args.resume:
        if not os.path.isfile(args.resume):
            raise ValueError(f"--resume: no checkpoint file at {args.resume!r}")
        check_sb3_zip(args.resume, "--resume")
        if args.overwrite:
            raise ValueError("--resume continues the run in --out; --overwrite would delete it: give one of them")
    check_out(args)
    return args


def check_sb3_zip(path: str, flag: str) -> None:
    """Refuse a file that is not an SB3 model archive (a zip holding ``data`` and
    ``policy.pth``) before SB3 opens it."""
    import zipfile

    if not zipfile.is_zipfile(path):
        raise ValueError(f"{flag}: {path!r} is not an SB3 model (.zip archive)")
    with zipfile.ZipFile(path) as z:
        missing = [n for n in ("data", "policy.pth") if n not in z.namelist()]
    if missing:
        raise ValueError(f"{flag}: {path!r} is a zip but not an SB3 model (it lacks {', '.join(missing)})")


#: What a run writes into its folder (``check_out`` refuses a folder holding any of them).
RUN_FILES = ("config.json", "final_model.zip", "timing.json", "learning_curve.csv", "learning_curve.png",
             "learning_curve.pdf")
RUN_FOLDERS = ("checkpoints", "tb")


def run_files(out: str) -> list[str]:
    """The files and folders of a run already in ``out`` (resumed runs' configs included)."""
    if not os.path.isdir(out):
        return []
    names = [n for n in os.listdir(out)
             if n in RUN_FILES or n in RUN_FOLDERS or (n.startswith("config_resume_") and n.endswith(".json"))]
    return sorted(os.path.join(out, n) for n in names)


def check_out(args: Args) -> None:
    """Refuse an unusable ``--out``, or one holding another run, before anything is written."""
    from undulating_marl.tools.report import check_out_path

    out = args.out
    check_out_path(out)
    existing = run_files(out)
    if existing and not (args.resume or args.overwrite):
        raise ValueError(f"--out {out!r} already holds a run ({', '.join(os.path.basename(p) for p in existing)}); "
                         "pass --resume <checkpoint> to continue it, --overwrite to replace it, or another --out")


def import_user_modules(args: Args) -> list[str]:
    """Import ``--import``'s modules (``undulating_marl.tools.plugins``): before the env's
    settings are read, so that a user's reward term can be weighted in ``--env``."""
    from undulating_marl.tools.plugins import import_plugins

    return import_plugins([s for s in args.imports.split(",") if s])


def env_settings(args: Args) -> dict[str, Any]:
    from undulating_marl.envs.settings import parse_json_settings
    from undulating_marl.envs.tasks import task_settings

    extra = parse_json_settings(args.env)
    task = args.task
    if args.scenario and task == "paper_gather":  # an Args built in Python, not by parse_args
        from undulating_marl.envs.scenarios import scenario_task

        task = scenario_task(args.scenario, "--scenario")
    return task_settings(task, **extra)  # a suite task's train split, or a paper task's field


def versions() -> dict[str, str]:
    import gymnasium
    import pettingzoo
    import stable_baselines3
    import torch

    import undulating_marl

    return {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__,
            "pettingzoo": pettingzoo.__version__, "undulating_marl": undulating_marl.__version__}


def curriculum_range(text: str) -> tuple[float, float]:
    """``--curriculum START,END`` as two difficulties in [0, 1]."""
    try:
        start, end = (float(x) for x in text.split(","))
    except ValueError as exc:
        raise ValueError(f"--curriculum must be START,END (two numbers in [0, 1]), got {text!r}") from exc
    if not (0.0 <= start <= 1.0 and 0.0 <= end <= 1.0):
        raise ValueError(f"--curriculum values must lie in [0, 1], got {text!r}")
    return start, end


def curriculum_callback(text: str, total: int):
    """An SB3 callback that sets the terrain difficulty to START + (END - START) x (the
    fraction of ``total`` timesteps done) at the end of every rollout (the curriculum
    hook of ``FormationVecEnv.set_difficulty``), and logs it."""
    from stable_baselines3.common.callbacks import BaseCallback

    start, end = curriculum_range(text)

    class Curriculum(BaseCallback):
        def _on_training_start(self) -> None:
            self._set(start)

        def _set(self, d: float) -> None:
            self.training_env.env_method("set_difficulty", d)
            self.logger.record("curriculum/difficulty", d)

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            self._set(start + (end - start) * min(self.num_timesteps / max(total, 1), 1.0))

    return Curriculum()


def stop_callback(seconds: float):
    """An SB3 callback that stops training at the end of a step, never in the middle of
    one (a checkpoint being written, say), once ``seconds`` of wall-clock time passed
    (0: no limit) or once Ctrl-C was pressed. Its ``reason`` says which
    (``"time_budget"``, ``"interrupted"``, or None). While it is installed, the first
    Ctrl-C asks for that stop and a second one interrupts at once."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Stop(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.deadline = time.perf_counter() + seconds if seconds > 0 else None
            self.reason: str | None = None

        def on_sigint(self, signum: int, frame: Any) -> None:
            if self.reason == "interrupted":
                raise KeyboardInterrupt
            self.reason = "interrupted"
            print("\nCtrl-C: stopping after this step and saving (Ctrl-C again to abort at once)", flush=True)

        def _on_step(self) -> bool:
            if self.reason is None and self.deadline is not None and time.perf_counter() >= self.deadline:
                self.reason = "time_budget"
            return self.reason is None

    return Stop()


def make_callbacks(args: Args, out: str, n_slots: int, n_robots: int):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

    class Curve(BaseCallback):
        """Per rollout: mean return and final formation error of the episodes that ended."""

        def __init__(self) -> None:
            super().__init__()
            self.returns: list[float] = []
            self.errors: list[float] = []
            self.wins: list[float] = []
            self.t0 = time.perf_counter()
            self.path = os.path.join(out, "learning_curve.csv")
            if not os.path.exists(self.path):
                with open(self.path, "w") as f:
                    f.write("timesteps,episodes,mean_return,mean_final_formation_error_m,success_rate,seconds\n")

        def _on_step(self) -> bool:
            from undulating_marl.core.task import DONE

            for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True):
                if done:
                    self.returns.append(info["episode"]["r"])
                    # mean follower distance to its slot at the episode's end
                    self.errors.append(info["final_measures"]["P"] / n_followers)
                    self.wins.append(float(info["final_measures"]["phase"] == DONE))
            return True

        def _on_rollout_end(self) -> None:
            if self.returns:
                r, e = float(np.mean(self.returns)), float(np.mean(self.errors))
                w = float(np.mean(self.wins))
                self.logger.record("rollout/ep_return_mean", r)
                self.logger.record("rollout/final_formation_error_m", e)
                self.logger.record("rollout/success_rate", w)
                with open(self.path, "a") as f:
                    f.write(f"{self.num_timesteps},{len(self.returns)},{r:.4f},{e:.4f},{w:.4f},"
                            f"{time.perf_counter() - self.t0:.2f}\n")
            self.returns, self.errors, self.wins = [], [], []

    n_followers = max(n_robots - 1, 1)
    every = max(args.checkpoint_every // n_slots, 1)
    ckpt = CheckpointCallback(every, os.path.join(out, "checkpoints"), name_prefix="ppo")
    return CallbackList([Curve(), ckpt])


def plot_curve(csv_path: str, png_path: str, task: str = "") -> list[str]:
    """This run's learning curve (success rate and mean episode return per robot, per
    rollout) as a PNG and a PDF beside it (``undulating_marl.tools.curves``, the axes
    it draws every algorithm's runs on)."""
    from undulating_marl.tools.curves import plot_curves, read_curve

    curve = read_curve(csv_path)
    return [] if curve is None else plot_curves({task or "this run": {"IPPO": [curve]}}, png_path,
                                                "IPPO learning curve")


def train(args: Args) -> str:
    """Train; returns the path of the final model."""
    import shutil

    from stable_baselines3 import PPO

    from undulating_marl.envs.sb3 import SB3VecEnv

    import_user_modules(args)
    settings = env_settings(args)
    out = args.out
    final = os.path.join(out, "final_model.zip")
    check_out(args)
    if args.overwrite:
        for path in run_files(out):  # only what a run writes: nothing else of the user's is touched
            shutil.rmtree(path) if os.path.isdir(path) else os.remove(path)
    os.makedirs(out, exist_ok=True)
    env = SB3VecEnv(args.num_envs, **settings)
    if args.curriculum and not env.config.is_bank:
        raise ValueError("--curriculum raises a terrain bank's difficulty: give a task (--task) or a terrain split "
                         "(--env '{\"terrain\": \"train\"}')")
    config = {"args": dataclasses.asdict(args), "env_settings": settings, "seed": args.seed,
              "n_slots": env.num_envs, "versions": versions(), "started": time.strftime("%Y-%m-%d %H:%M:%S"),
              "command": " ".join(sys.argv)}
    cfg_path = os.path.join(out, "config.json")
    if args.resume and os.path.exists(cfg_path):
        cfg_path = os.path.join(out, f"config_resume_{int(time.time())}.json")
    with open(cfg_path, "w") as f:
        json.dump(config, f, indent=2)
    run = start_wandb(args, out, config)
    if args.resume:
        model = PPO.load(args.resume, env=env, device=args.device)
        reset = False
    else:
        arch = [int(x) for x in args.net_arch.split(",") if x]
        batch = max(args.n_steps * env.num_envs // args.n_minibatches, 2)
        model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=batch, n_epochs=args.n_epochs,
                    learning_rate=args.learning_rate, gamma=args.gamma, gae_lambda=args.gae_lambda,
                    clip_range=args.clip_range, ent_coef=args.ent_coef, seed=args.seed, device=args.device,
                    policy_kwargs={"net_arch": arch}, tensorboard_log=os.path.join(out, "tb"), verbose=0)
        reset = True
    remaining = args.total_timesteps - (model.num_timesteps if args.resume else 0)
    if remaining <= 0:
        raise SystemExit(f"the checkpoint is already at {model.num_timesteps} >= --total-timesteps")
    t0 = time.perf_counter()
    start_steps = model.num_timesteps
    callbacks = make_callbacks(args, out, env.num_envs, env.config.n_robots)
    from stable_baselines3.common.callbacks import CallbackList

    stop = stop_callback(args.time_budget)
    extra = [curriculum_callback(args.curriculum, args.total_timesteps)] if args.curriculum else []
    callbacks = CallbackList([callbacks, *extra, stop])
    import signal
    import threading

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGINT, stop.on_sigint)
    try:
        model.learn(remaining, callback=callbacks, progress_bar=args.progress_bar, reset_num_timesteps=reset,
                    tb_log_name="ppo")
    except KeyboardInterrupt:  # the second Ctrl-C: mid-step, so what the step was writing may be partial
        stop.reason = "interrupted"
        print("\ninterrupted: writing the model, curve and timing so far")
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    stopped = stop.reason or "completed"
    seconds = time.perf_counter() - t0
    trained = model.num_timesteps - start_steps
    model.save(final)
    with open(os.path.join(out, "timing.json"), "w") as f:
        json.dump({"timesteps": trained, "seconds": seconds, "timesteps_per_s": trained / max(seconds, 1e-9),
                   "stopped": stopped, "total_timesteps": model.num_timesteps}, f, indent=2)
    if not plot_curve(os.path.join(out, "learning_curve.csv"), os.path.join(out, "learning_curve.png"), args.task):
        print("no learning_curve.png: matplotlib missing (pip install 'undulating_marl[render]') or no episode ended")
    if run is not None:
        run.summary.update({"timesteps": trained, "seconds": seconds, "stopped": stopped})
        run.finish()
    print(f"trained {trained:,} timesteps in {seconds:.0f} s ({trained / max(seconds, 1e-9):,.0f}/s, {stopped}); "
          f"model: {final}")
    return final


def start_wandb(args: Args, out: str, config: dict[str, Any]) -> Any:
    """A Weights & Biases run syncing the TensorBoard logs, or None without ``--wandb``."""
    if not args.wandb:
        return None
    try:
        import wandb
    except ImportError as exc:
        raise ImportError("--wandb needs Weights & Biases: pip install 'undulating_marl[wandb]'") from exc
    return wandb.init(project=args.wandb, dir=out, mode=args.wandb_mode, config=config, sync_tensorboard=True,
                      name=os.path.basename(os.path.abspath(out)))


def main(argv: list[str] | None = None) -> int:
    try:
        args = parse_args(argv)
        env_settings(args)
    except ValueError as exc:
        print(f"train_ppo: {exc}", file=sys.stderr)
        return 2
    train(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
