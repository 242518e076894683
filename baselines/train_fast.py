"""Fast IPPO / MAPPO on the batched core: one file, the whole loop in arrays, no collector.

    python baselines/train_fast.py --task gather --algo mappo --robot-steps 3000000 --out runs/fast_mappo

In the spirit of CleanRL's and PureJaxRL's single-file PPO. The env is
:class:`undulating_marl.envs.vector.FormationVecEnv` (numpy, every environment in one
call); observations go to torch with ``torch.from_numpy`` (no copy), the rollout lives in
preallocated tensors of shape (steps, envs, robots, ...), and GAE, the loss and the
minibatches run on those tensors. Nothing is assembled per step (no TensorDict, no
collector): the point is to train at the speed of the learner, not of the plumbing.

The learning problem is the one ``train_mappo_torchrl.py`` solves, so that the two agree:

* the actor: a shared MLP per robot (2 x 64, tanh) to the (loc, scale) of a TanhNormal
  over the 2 actions, as there; the log-probability is that of the pre-tanh sample with
  the tanh's Jacobian; the entropy bonus is the Gaussian's, before the tanh (TorchRL
  estimates the TanhNormal's from a sample; at the weight 1e-4 the two differ little);
* the critic: ``--algo mappo`` a centralised MLP (2 x 128) on the env's global
  ``state()`` to a value per robot, as there; ``--algo ippo`` a shared MLP per robot
  (2 x 64) on its own observation;
* GAE per robot (gamma 0.98, lambda 0.95), each robot's trace cut at its own end. A robot
  that reaches the time limit is bootstrapped from the value of its last observation
  (or the last global state), one that topples is not; a robot that has left its
  episode is masked out of the loss until its team resets, as there;
* PPO's clipped objective (0.2), the critic's smooth-L1 error (TorchRL's default), Adam 3e-4, gradients
  clipped at 1.0, ``--epochs`` passes over the batch in minibatches of ``--minibatch``
  frames (an environment step of all its robots; the centralised critic runs once per
  frame), each term averaged over the robots that were in their episode.

``--open-loop`` is SMACv2's open-loop baseline: the actor sees only the episode's time and
its robot's index (:func:`open_loop_features`), never the observation, so a task it
solves does not need perception or coordination (``benchmarks/open_loop.py``).

``--eval-every N`` runs the evaluation protocol of Gorsane et al. (2022)
(:mod:`undulating_marl.tools.protocol`): every N robot-steps (a multiple of the batch) and
at the end, the current policy plays ``--eval-episodes`` episodes on the task's held-out
test fields (:func:`~undulating_marl.tools.protocol.eval_fields`), once sampling its
actions (``stochastic``) and once with its mean action (``deterministic``), recording
success, the normalised score and the return of every episode. At the end, the
evaluated policy with the best mean stochastic score (the headline mode; the earliest
of equals) plays 10x the episodes in both modes: the absolute metric. The evaluations
run on their own env and their own torch generator, so the training is the same with
them as without (tested).

Outputs under ``--out``: ``learning_curve.csv`` (per batch: robot-steps, episodes ended,
their episode return per robot and success rate, seconds: the columns both other
scripts write, for ``undulating_marl.tools.curves``), ``timing.json`` (robot-steps,
seconds, the training's rate, why it stopped, the arguments, the evaluations' count and
seconds), ``policy_net.pt`` (the actor's weights and sizes, read with
``weights_only=True`` by :func:`load_actor`) and ``checkpoint.pt`` (everything needed to
continue: ``--resume`` carries on from it to ``--robot-steps``). With ``--eval-every``
also ``metrics.json`` (the run's evaluations in marl-eval's layout, ``absolute_metrics``
last once the run is complete) and ``best_policy.pt`` (the best evaluated policy, as
``policy_net.pt``); the checkpoint then holds every evaluated policy's weights and is
also written after each evaluation, so a killed run resumes from its last one.
Deterministic for a seed on one machine (torch's and the env's generators are seeded,
and saved in the checkpoint); a resumed run gives the weights and evaluations of an
unbroken one. ``--time-budget`` stops after that many seconds, at the end of a batch.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import math
import os
import sys
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from torch import nn

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

#: What a run writes into ``--out`` (a folder holding any of them is refused without --overwrite or --resume).
RUN_FILES = ("learning_curve.csv", "timing.json", "policy_net.pt", "checkpoint.pt", "metrics.json", "best_policy.pt")
#: Episodes per evaluation without ``--eval-episodes``: the benchmark tables' 40 test fields.
EVAL_EPISODES = 40
#: The seed of every evaluation env's reset: every evaluation meets the same fields and start poses.
EVAL_SEED = 0
#: What a resumed run must share with the run it continues (``--robot-steps`` and ``--time-budget`` may change).
RESUME_SAME = ("task", "algo", "open_loop", "num_envs", "steps", "seed", "env", "eval_every", "eval_episodes")


class Actor(nn.Module):
    """Observation (..., obs) -> (loc, scale) of a TanhNormal over 2 actions, shared by the robots."""

    def __init__(self, obs_dim: int, cells: int = 64):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_dim, cells), nn.Tanh(), nn.Linear(cells, cells), nn.Tanh(),
                                 nn.Linear(cells, 4))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw = self.net(obs).chunk(2, dim=-1)
        return loc, nn.functional.softplus(raw + 0.5413) + 1e-4  # softplus(0.5413) = 1: scale 1 at raw 0


class Critic(nn.Module):
    """IPPO: observation (..., m, obs) -> value (..., m); MAPPO: state (..., S) -> value per robot (..., m)."""

    def __init__(self, in_dim: int, n_out: int, cells: int):
        super().__init__()
        self.n_out = n_out
        self.net = nn.Sequential(nn.Linear(in_dim, cells), nn.Tanh(), nn.Linear(cells, cells), nn.Tanh(),
                                 nn.Linear(cells, n_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        v = self.net(x)
        return v.squeeze(-1) if self.n_out == 1 else v


def log_prob(loc: torch.Tensor, scale: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """log-density of the action tanh(u) under TanhNormal(loc, scale), summed over the 2 actions."""
    normal = -0.5 * ((u - loc) / scale) ** 2 - torch.log(scale) - 0.5 * math.log(2 * math.pi)
    jacobian = 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))  # log(1 - tanh(u)^2), stably
    return (normal - jacobian).sum(-1)


def open_loop_features(steps: np.ndarray, max_cycles: int, m: int) -> np.ndarray:
    """What an open-loop policy sees, (B, m, 1 + m) float32: the episode's time, steps
    over ``max_cycles``, and the robot's index among the agents, one-hot (the robots share
    one network). Nothing about the state: SMACv2's test of whether a task needs its
    observations at all."""
    b = len(steps)
    out = np.zeros((b, m, 1 + m), np.float32)
    out[:, :, 0] = (np.asarray(steps, np.float32) / float(max_cycles))[:, None]
    out[:, np.arange(m), 1 + np.arange(m)] = 1.0
    return out


def gae(rewards: torch.Tensor, values: torch.Tensor, next_values: torch.Tensor, terminated: torch.Tensor,
        done: torch.Tensor, gamma: float, lmbda: float) -> torch.Tensor:
    """Advantages (T, ...) per robot. ``next_values[t]`` is the value after step t (of the
    last observation where the robot's episode ended at t); ``terminated[t]``: no
    bootstrap after t; ``done[t]``: the robot's trace ends at t (terminated or truncated,
    or its team reset)."""
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        delta = rewards[t] + gamma * next_values[t] * (~terminated[t]) - values[t]
        last = delta + gamma * lmbda * (~done[t]) * last
        adv[t] = last
    return adv


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The arguments, checked (:func:`check_args`): ``ValueError`` naming the flag."""
    args = parser().parse_args(argv)
    check_args(args)
    return args


def parser() -> argparse.ArgumentParser:
    """The command line, unchecked (``baselines/benchmark.py`` reads a cell's batch from it)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="gather", help="a suite task (its train split) or a paper task")
    ap.add_argument("--algo", default="mappo", choices=("mappo", "ippo"),
                    help="mappo: centralised critic on the global state; ippo: a critic on each robot's observation")
    ap.add_argument("--num-envs", type=int, default=256, help="environments in the batched env")
    ap.add_argument("--steps", type=int, default=32, help="steps of every environment per batch")
    ap.add_argument("--robot-steps", type=int, default=3_000_000,
                    help="the budget: robot-steps of the learning agents, rounded up to whole batches")
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--minibatch", type=int, default=2048, help="frames (environment steps of every robot) per "
                    "minibatch, as train_mappo_torchrl.py counts them")
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--gamma", type=float, default=0.98)
    ap.add_argument("--lmbda", type=float, default=0.95)
    ap.add_argument("--clip", type=float, default=0.2)
    ap.add_argument("--entropy", type=float, default=1e-4)
    ap.add_argument("--open-loop", action="store_true",
                    help="the open-loop baseline: the actor sees only the time step and its robot's index "
                         "(open_loop_features), not the observation; the critic is unchanged")
    ap.add_argument("--eval-every", type=int, default=None, metavar="ROBOT_STEPS",
                    help="evaluate the policy every this many robot-steps (a multiple of the batch, --steps x "
                         "--num-envs x the task's agents) and at the end, on the task's held-out test fields, "
                         "stochastic and deterministic; the best policy then plays 10x the episodes (the absolute "
                         "metric). Off unless given")
    ap.add_argument("--eval-episodes", type=int, default=None,
                    help=f"episodes per evaluation (default {EVAL_EPISODES}, the benchmark tables' test fields); "
                         "needs --eval-every")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--time-budget", type=float, default=0.0, help="stop after this many seconds (0: no limit)")
    ap.add_argument("--env", default="{}", help="EnvConfig settings over the task's, as JSON")
    ap.add_argument("--out", default="runs/fast")
    ap.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    ap.add_argument("--resume", action="store_true",
                    help="continue the run in --out from its checkpoint.pt (unpickled: it holds the env's state; resume "
                         "only runs you made)")
    return ap


def check_args(args: argparse.Namespace) -> None:
    """Refuse bad arguments before any work (``ValueError`` naming the flag)."""
    from undulating_marl.envs.settings import parse_json_settings
    from undulating_marl.envs.tasks import task_settings
    from undulating_marl.tools.report import check_out_path

    for name in ("num_envs", "steps", "robot_steps", "epochs", "minibatch"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    for name, ok, rule in (("lr", lambda x: x > 0, "> 0"), ("gamma", lambda x: 0 < x <= 1, "in (0, 1]"),
                           ("lmbda", lambda x: 0 <= x <= 1, "in [0, 1]"), ("clip", lambda x: x > 0, "> 0"),
                           ("entropy", lambda x: x >= 0, ">= 0"), ("time_budget", lambda x: x >= 0, ">= 0")):
        value = getattr(args, name)
        if not (math.isfinite(value) and ok(value)):
            raise ValueError(f"--{name.replace('_', '-')} must be a finite number {rule}, got {value}")
    if not 0 <= args.seed < 2**63:
        raise ValueError(f"--seed must be in [0, 2**63), got {args.seed}")
    settings = task_settings(args.task, **parse_json_settings(args.env))
    if settings.get("action_type", "continuous") != "continuous":
        raise ValueError("--env: this trainer learns continuous actions (a TanhNormal policy)")
    check_eval_args(args, settings)
    check_out_path(args.out)
    existing = [n for n in RUN_FILES if os.path.exists(os.path.join(args.out, n))]
    if args.resume and args.overwrite:
        raise ValueError("--resume continues the run in --out; --overwrite would delete it: give one of them")
    if args.resume and not os.path.exists(os.path.join(args.out, "checkpoint.pt")):
        raise ValueError(f"--resume: no checkpoint.pt in {args.out!r}")
    if existing and not (args.overwrite or args.resume):
        raise ValueError(f"--out {args.out!r} already holds a run ({', '.join(existing)}); pass --resume to continue "
                         "it, --overwrite to replace it, or another --out")
    if args.resume:
        check_resume(args)


def check_eval_args(args: argparse.Namespace, settings: dict[str, Any]) -> None:
    """The evaluation flags: ``--eval-every`` >= 1 and a whole number of batches, on a suite
    task (a paper task has no test fields); ``--eval-episodes`` >= 1, only with
    ``--eval-every``. Sets ``args.eval_episodes`` to its default where evaluating."""
    from undulating_marl.core.config import EnvConfig
    from undulating_marl.envs.tasks import ALL_TASKS, task_name

    if args.eval_every is None:
        if args.eval_episodes is not None:
            raise ValueError("--eval-episodes needs --eval-every (how often to evaluate)")
        return
    if args.eval_every < 1:
        raise ValueError(f"--eval-every must be >= 1 robot-steps, got {args.eval_every}")
    if ALL_TASKS[task_name(args.task)].terrain == "paper":
        raise ValueError(f"--eval-every evaluates on the task's held-out test fields; the paper task {args.task!r} has "
                         "none: give a suite task")
    m = EnvConfig.from_settings(settings).n_agents
    batch = args.steps * args.num_envs * m
    if args.eval_every % batch:
        below = max(batch, args.eval_every // batch * batch)
        raise ValueError(f"--eval-every must be a multiple of the batch, --steps x --num-envs x {m} agents = "
                         f"{args.steps} x {args.num_envs} x {m} = {batch:,} robot-steps; got {args.eval_every:,} "
                         f"(e.g. {below:,} or {below + batch:,})")
    if args.eval_episodes is None:
        args.eval_episodes = EVAL_EPISODES
    if args.eval_episodes < 1:
        raise ValueError(f"--eval-episodes must be >= 1, got {args.eval_episodes}")


def run_args(args: argparse.Namespace) -> dict[str, Any]:
    """The arguments a run records in its ``timing.json`` (all but where it is written)."""
    return {k: v for k, v in vars(args).items() if k not in ("out", "overwrite", "resume")}


def check_resume(args: argparse.Namespace) -> None:
    """``ValueError`` where ``--resume`` would continue a run under other settings than
    it was trained with (:data:`RESUME_SAME`, read from its ``timing.json``): its
    evaluations and weights would then be of two different runs."""
    path = os.path.join(args.out, "timing.json")
    try:
        with open(path) as f:
            before = json.load(f).get("args")
    except (OSError, ValueError):
        before = None
    if before is None:
        if args.eval_every is not None:
            raise ValueError(f"--resume --eval-every: the run in {args.out!r} records no arguments (a run of an older "
                             "train_fast.py), so its evaluations cannot be continued; train it again")
        return
    asked = run_args(args)
    for key in RESUME_SAME:
        if before.get(key) != asked.get(key):
            raise ValueError(f"--resume: the run in {args.out!r} was trained with --{key.replace('_', '-')} "
                             f"{before.get(key)!r}, not {asked.get(key)!r}; resume it with the same settings, or "
                             "--overwrite it")


def train(args: argparse.Namespace) -> dict[str, Any]:
    from undulating_marl.core.task import DONE
    from undulating_marl.envs.settings import parse_json_settings
    from undulating_marl.envs.tasks import task_settings
    from undulating_marl.envs.vector import FormationVecEnv

    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    settings = task_settings(args.task, **parse_json_settings(args.env))
    vec = FormationVecEnv(args.num_envs, **settings)
    cols = np.flatnonzero(vec.agent_mask)
    b, m, d = args.num_envs, len(cols), vec.config.obs_size
    open_loop = bool(getattr(args, "open_loop", False))
    d_pol = 1 + m if open_loop else d  # what the actor reads
    actor = Actor(d_pol)
    critic = Critic(vec.config.state_size, m, 128) if args.algo == "mappo" else Critic(d, 1, 64)
    params = [*actor.parameters(), *critic.parameters()]
    optim = torch.optim.Adam(params, args.lr)
    os.makedirs(args.out, exist_ok=True)
    ckpt_path = os.path.join(args.out, "checkpoint.pt")
    curve_path = os.path.join(args.out, "learning_curve.csv")
    evals = Evaluator(args, d_pol, m, int(vec.config.max_cycles), open_loop) if args.eval_every else None
    done_steps, elapsed = 0, 0.0
    obs_np, _ = vec.reset(seed=args.seed)
    if args.resume:
        ck = torch.load(ckpt_path, weights_only=False)  # our own file: it holds the env's generator state
        actor.load_state_dict(ck["actor"])
        critic.load_state_dict(ck["critic"])
        optim.load_state_dict(ck["optim"])
        torch.set_rng_state(ck["torch_rng"])
        vec.world.current = ck["world"]
        vec.world.rng = ck["env_rng"]
        vec.episode_returns, vec.episode_lengths = ck["episode_returns"], ck["episode_lengths"]
        obs_np = ck["obs"]
        vec._obs = obs_np.copy()  # the rows of robots that have left are their last observations
        done_steps, elapsed = ck["robot_steps"], ck["seconds"]
        if evals is not None:
            evals.restore(ck.get("evals") or {"steps": [], "weights": [], "seconds": 0.0}, done_steps)
        truncate_curve(curve_path, done_steps)
    mode = "a" if args.resume else "w"
    curve = open(curve_path, mode)
    if not args.resume:
        curve.write("robot_steps,episodes,episode_return,success_rate,seconds\n")
    t_steps = args.steps
    obs_buf = torch.zeros(t_steps, b, m, d)
    pobs_buf = torch.zeros(t_steps, b, m, d_pol) if open_loop else obs_buf
    state_buf = torch.zeros(t_steps, b, vec.config.state_size) if args.algo == "mappo" else None
    u_buf = torch.zeros(t_steps, b, m, 2)
    logp_buf = torch.zeros(t_steps, b, m)
    val_buf = torch.zeros(t_steps, b, m)
    next_val = torch.zeros(t_steps, b, m)
    rew_buf = torch.zeros(t_steps, b, m)
    mask_buf = torch.zeros(t_steps, b, m, dtype=torch.bool)
    term_buf = torch.zeros(t_steps, b, m, dtype=torch.bool)
    done_buf = torch.zeros(t_steps, b, m, dtype=torch.bool)
    ended_at = torch.zeros(t_steps, b, dtype=torch.bool)
    final_val = torch.zeros(t_steps, b, m)
    full = np.zeros((b, vec.n, 2), np.float32)
    t0 = time.perf_counter() - elapsed
    stopped = "completed"
    from undulating_marl.envs.tasks import ALL_TASKS, task_name

    timing: dict[str, Any] = {"robot_steps_asked": args.robot_steps, "task": args.task,
                              "task_id": ALL_TASKS[task_name(args.task)].id, "obs_size": d, "algo": args.algo,
                              "open_loop": open_loop, "num_envs": b, "steps": t_steps, "epochs": args.epochs,
                              "minibatch": args.minibatch, "args": run_args(args)}

    def value_of(o: np.ndarray, s: np.ndarray | None) -> torch.Tensor:
        with torch.inference_mode():
            return critic(torch.from_numpy(s)) if args.algo == "mappo" else critic(torch.from_numpy(o))

    def save(status: str) -> None:
        """The checkpoint, the evaluations in marl-eval's layout and timing.json (``stopped``:
        ``status``), each written whole."""
        seconds = time.perf_counter() - t0
        state = {"actor": actor.state_dict(), "critic": critic.state_dict(), "optim": optim.state_dict(),
                 "torch_rng": torch.get_rng_state(), "world": vec.world.current, "env_rng": vec.world.rng,
                 "episode_returns": vec.episode_returns, "episode_lengths": vec.episode_lengths, "obs": obs_np,
                 "robot_steps": done_steps, "seconds": seconds, "evals": evals.state() if evals else None}
        write_atomically(ckpt_path, lambda tmp: torch.save(state, tmp))
        if evals is not None:
            write_json(os.path.join(args.out, "metrics.json"), evals.layout())
        train_s = max(seconds - (evals.seconds if evals else 0.0), 1e-9)
        timing.update(robot_steps=done_steps, timesteps=done_steps, seconds=seconds,
                      timesteps_per_s=done_steps / train_s, stopped=status,
                      eval=evals.summary() if evals else None)
        write_json(os.path.join(args.out, "timing.json"), timing)

    per_batch = t_steps * b * m
    while done_steps < args.robot_steps:
        ended_returns: list[float] = []
        ended_success: list[float] = []
        state_np = vec.state() if args.algo == "mappo" else None
        for t in range(t_steps):
            o = torch.from_numpy(np.ascontiguousarray(obs_np[:, cols]))
            mask_buf[t] = torch.from_numpy(vec.world.alive[:, cols])
            obs_buf[t] = o
            po = torch.from_numpy(open_loop_features(vec.world.steps, vec.config.max_cycles, m)) if open_loop else o
            pobs_buf[t] = po
            if state_buf is not None:
                state_buf[t] = torch.from_numpy(state_np)
            with torch.inference_mode():
                loc, scale = actor(po)
                u = loc + scale * torch.randn_like(loc)
                logp_buf[t] = log_prob(loc, scale, u)
                val_buf[t] = critic(state_buf[t]) if state_buf is not None else critic(o)
            u_buf[t] = u
            full[:, cols] = torch.tanh(u).numpy()
            obs_np, rew, term, trunc, info = vec.step(full)
            rew_buf[t] = torch.from_numpy(rew[:, cols])
            term_t = torch.from_numpy(term[:, cols])
            ended = info["_final"]
            term_buf[t] = term_t
            done_buf[t] = term_t | torch.from_numpy(trunc[:, cols]) | torch.from_numpy(ended)[:, None]
            state_np = vec.state() if args.algo == "mappo" else None
            ended_at[t] = torch.from_numpy(ended)
            if ended.any():  # the value after the last step of an episode: of its last observation, not the reset's
                last_o = np.ascontiguousarray(info["final_observation"][ended][:, cols])
                last_s = info["final_state"][ended] if args.algo == "mappo" else None
                final_val[t][torch.from_numpy(ended)] = value_of(last_o, last_s)
                ended_returns += info["episode_return"][ended][:, cols].mean(axis=1).tolist()
                ended_success += (info["final_measures"]["phase"][ended] == DONE).astype(float).tolist()
        # the value after step t is the value at step t + 1 (one forward per step, above), but
        # where an episode ended at t, that of its last observation
        next_val[:-1] = val_buf[1:]
        next_val[-1] = value_of(np.ascontiguousarray(obs_np[:, cols]), state_np)
        next_val = torch.where(ended_at[..., None], final_val, next_val)
        adv = gae(rew_buf, val_buf, next_val, term_buf, done_buf, args.gamma, args.lmbda)
        frames = t_steps * b
        data = {"obs": obs_buf.reshape(frames, m, d), "pobs": pobs_buf.reshape(frames, m, d_pol),
                "u": u_buf.reshape(frames, m, 2),
                "logp": logp_buf.reshape(frames, m), "adv": adv.reshape(frames, m),
                "ret": (adv + val_buf).reshape(frames, m), "mask": mask_buf.reshape(frames, m).float()}
        if state_buf is not None:
            data["state"] = state_buf.reshape(frames, -1)
        for _ in range(args.epochs):
            order = torch.randperm(frames)
            for start in range(0, frames, args.minibatch):
                idx = order[start:start + args.minibatch]
                w = data["mask"][idx]
                count = w.sum().clamp(min=1.0)
                loc, scale = actor(data["pobs"][idx])
                ratio = torch.exp(log_prob(loc, scale, data["u"][idx]) - data["logp"][idx])
                a = data["adv"][idx]
                pg = -(torch.min(ratio * a, ratio.clamp(1 - args.clip, 1 + args.clip) * a) * w).sum() / count
                v = critic(data["state"][idx]) if state_buf is not None else critic(data["obs"][idx])
                vloss = (nn.functional.smooth_l1_loss(v, data["ret"][idx], reduction="none") * w).sum() / count
                entropy = ((0.5 + 0.5 * math.log(2 * math.pi) + torch.log(scale)).sum(-1) * w).sum() / count
                loss = pg + vloss - args.entropy * entropy
                optim.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(params, 1.0)
                optim.step()
        done_steps += per_batch
        seconds = time.perf_counter() - t0
        curve.write(f"{done_steps},{len(ended_returns)},"
                    f"{np.mean(ended_returns) if ended_returns else float('nan'):.5f},"
                    f"{np.mean(ended_success) if ended_success else float('nan'):.4f},{seconds:.2f}\n")
        curve.flush()
        finished = done_steps >= args.robot_steps
        if evals is not None and (done_steps % args.eval_every == 0 or finished):
            evals.record(actor, done_steps)
            if not finished:
                save("running")  # a run killed from here on resumes from this evaluation
        if args.time_budget and seconds >= args.time_budget and not finished:
            stopped = "time_budget"
            break
    curve.close()

    def policy_file(net: Actor, name: str) -> None:
        data = {"state_dict": net.state_dict(), "obs_dim": d_pol, "n_agents": m, "task": args.task,
                "open_loop": open_loop, "max_cycles": int(vec.config.max_cycles)}
        write_atomically(os.path.join(args.out, name), lambda tmp: torch.save(data, tmp))

    if evals is not None and stopped == "completed":
        policy_file(evals.finish(actor), "best_policy.pt")
    policy_file(actor, "policy_net.pt")
    save(stopped)
    rate = f"{timing['timesteps_per_s']:,.0f} robot-steps/s of training"
    if evals is not None:
        rate += f"; {len(evals.steps)} evaluations in {evals.seconds:.0f} s"
    print(f"trained {done_steps:,} robot-steps in {timing['seconds']:.0f} s ({rate}, {stopped}); {args.out}")
    return timing


def actor_fn(actor: Actor, open_loop: bool, m: int, max_cycles: int,
             generator: torch.Generator | None = None) -> Any:
    """``act(obs, steps=None) -> actions`` (B, m, 2) as numpy of an :class:`Actor`, for
    observations (B, m, obs): the deterministic policy (tanh of the mean), or with
    ``generator`` the stochastic one (tanh of a sample drawn from that generator alone,
    so acting never moves torch's global stream). An open-loop actor reads only
    ``steps`` (B,), each environment's steps since its reset. ``act.open_loop`` says which."""

    def act(obs: np.ndarray, steps: np.ndarray | None = None) -> np.ndarray:
        if open_loop:
            if steps is None:
                raise ValueError("an open-loop policy: give each environment's steps since its reset")
            x = open_loop_features(np.asarray(steps), max_cycles, m)
        else:
            x = np.asarray(obs, np.float32)
        with torch.inference_mode():
            loc, scale = actor(torch.as_tensor(x))
            u = loc if generator is None else loc + scale * torch.randn(loc.shape, generator=generator)
        return torch.tanh(u).numpy()

    act.open_loop = open_loop  # type: ignore[attr-defined]
    return act


def load_actor(path: str, stochastic: bool = False, seed: int = 0) -> Any:
    """:func:`actor_fn` of a run's ``policy_net.pt`` (or ``best_policy.pt``): the
    deterministic policy, or with ``stochastic`` actions sampled from a generator seeded
    ``seed``. Read with ``weights_only=True`` (no code in the file runs)."""
    data = torch.load(path, weights_only=True)
    with torch.random.fork_rng(devices=[]):  # a new module's initial weights must not move torch's stream
        actor = Actor(int(data["obs_dim"]))
    actor.load_state_dict(data["state_dict"])
    actor.eval()
    generator = torch.Generator().manual_seed(seed) if stochastic else None
    return actor_fn(actor, bool(data.get("open_loop", False)), int(data["n_agents"]), int(data.get("max_cycles", 1)),
                    generator)


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """torch on one thread inside (restored after): an evaluation's forwards are small,
    and between the env's parallel numba kernels torch's spinning workers took the
    cores from them (a mission evaluation of 40 episodes: 47 s with torch's default 2
    threads, 6 s with 1, on the 2-core machine under load)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def noise_seed(seed: int, step_count: int, absolute: bool = False) -> int:
    """The seed of a stochastic evaluation's actions: one per run, evaluation step and kind."""
    return int(np.random.SeedSequence([seed, step_count, int(absolute)]).generate_state(1, np.uint64)[0])


class Evaluator:
    """The protocol's evaluations of one run (module docstring): each evaluation step's
    per-episode results in marl-eval's layout (:func:`undulating_marl.tools.protocol.step_entry`)
    with the weights of the policy evaluated, and at the end the absolute metric of the best."""

    def __init__(self, args: argparse.Namespace, d_pol: int, m: int, max_cycles: int, open_loop: bool):
        from undulating_marl.envs.settings import parse_json_settings
        from undulating_marl.tools.protocol import ABSOLUTE_FACTOR, eval_fields

        self.args, self.d_pol, self.m, self.max_cycles, self.open_loop = args, d_pol, m, max_cycles, open_loop
        self.overrides = parse_json_settings(args.env)
        self.fields = eval_fields(args.task, args.eval_episodes)
        self.absolute_fields = eval_fields(args.task, ABSOLUTE_FACTOR * args.eval_episodes)
        self.steps: list[dict[str, Any]] = []
        self.weights: list[dict[str, torch.Tensor]] = []
        self.absolute: dict[str, Any] | None = None
        self.best: int | None = None
        self.seconds = 0.0  # of every evaluation, the absolute metric's included
        self.absolute_seconds = 0.0

    def play(self, actor: Actor, fields: np.ndarray, noise: int) -> dict[str, dict[str, Any]]:
        """One evaluation of ``actor`` in both modes: one episode per entry of ``fields``."""
        import benchmark

        from undulating_marl.tools.protocol import MODES

        t0 = time.perf_counter()
        cells = {}
        with one_torch_thread():
            for mode in MODES:
                gen = torch.Generator().manual_seed(noise) if mode == "stochastic" else None
                act = benchmark.actor_policy(actor_fn(actor, self.open_loop, self.m, self.max_cycles, gen))
                cells[mode] = benchmark.run_cell(self.args.task, "test", act, fields, EVAL_SEED, self.overrides)
        self.seconds += time.perf_counter() - t0
        return cells

    def record(self, actor: Actor, step_count: int) -> None:
        """Evaluate ``actor`` after ``step_count`` robot-steps and keep its weights."""
        from undulating_marl.tools.protocol import step_entry

        self.steps.append(step_entry(step_count, self.play(actor, self.fields, noise_seed(self.args.seed, step_count))))
        self.weights.append({k: v.detach().clone() for k, v in actor.state_dict().items()})

    def finish(self, live: Actor) -> Actor:
        """The absolute metric: the best evaluated policy (:func:`~undulating_marl.tools.protocol.best_step`)
        over 10x the episodes, both modes; returns that policy (a copy of ``live`` with
        its weights: a new module would draw its initial weights from torch's stream)."""
        from undulating_marl.tools.protocol import absolute_entry, best_step

        self.best = best_step(self.steps)
        actor = copy.deepcopy(live)
        actor.load_state_dict(self.weights[self.best])
        step_count = self.steps[self.best]["step_count"]
        before = self.seconds
        self.absolute = absolute_entry(self.play(actor, self.absolute_fields,
                                                 noise_seed(self.args.seed, step_count, absolute=True)))
        self.absolute_seconds = self.seconds - before
        return actor

    def state(self) -> dict[str, Any]:
        return {"steps": self.steps, "weights": self.weights, "seconds": self.seconds}

    def restore(self, state: dict[str, Any], robot_steps: int) -> None:
        """Continue from a checkpoint's :meth:`state`, after ``robot_steps``. An evaluation
        off the ``--eval-every`` grid was the end of a shorter budget: it is dropped
        unless it is this run's end too, so a run resumed to a larger budget records what
        an unbroken one would. The absolute metric is measured again at the new end."""
        keep = [k for k, s in enumerate(state["steps"])
                if s["step_count"] % self.args.eval_every == 0 or s["step_count"] >= self.args.robot_steps]
        self.steps = [state["steps"][k] for k in keep]
        self.weights = [state["weights"][k] for k in keep]
        self.seconds = float(state["seconds"])
        if any(s["step_count"] > robot_steps for s in self.steps):
            raise ValueError("the checkpoint's evaluations run past its robot-steps: not this run's checkpoint")

    def summary(self) -> dict[str, Any]:
        """What ``timing.json`` says of the evaluations."""
        from undulating_marl.tools.protocol import ABSOLUTE_FACTOR, HEADLINE

        best = None if self.best is None else self.steps[self.best]["step_count"]
        return {"every": self.args.eval_every, "episodes": self.args.eval_episodes,
                "absolute_episodes": ABSOLUTE_FACTOR * self.args.eval_episodes, "evaluations": len(self.steps),
                "step_counts": [s["step_count"] for s in self.steps], "best_step_count": best,
                "best_by": f"mean score_{HEADLINE} (mean success_{HEADLINE} without score references)",
                "env_seed": EVAL_SEED, "seconds": self.seconds, "absolute_seconds": self.absolute_seconds}

    def layout(self) -> dict[str, Any]:
        """The run in marl-eval's layout (:func:`undulating_marl.tools.protocol.run_layout`)."""
        from undulating_marl.envs.tasks import ALL_TASKS, task_name
        from undulating_marl.tools.protocol import run_layout

        return run_layout(ALL_TASKS[task_name(self.args.task)].id, algo_name(self.args), self.args.seed, self.steps,
                          self.absolute)


def algo_name(args: argparse.Namespace) -> str:
    """The run's algorithm in marl-eval's layout: ``MAPPO``, ``IPPO``, ``MAPPO_open_loop``."""
    return args.algo.upper() + ("_open_loop" if getattr(args, "open_loop", False) else "")


def write_atomically(path: str, save: Any) -> None:
    """``save(tmp)`` then rename over ``path``: a run killed while writing leaves the old file whole."""
    tmp = path + ".tmp"
    save(tmp)
    os.replace(tmp, path)


def write_json(path: str, data: Any) -> None:
    def save(tmp: str) -> None:
        with open(tmp, "w") as f:
            json.dump(data, f, indent=1)

    write_atomically(path, save)


def truncate_curve(path: str, robot_steps: int) -> None:
    """Drop the rows of ``learning_curve.csv`` past ``robot_steps`` (batches trained after
    the checkpoint by a run that was then killed), so a resumed run's curve has no twice-run batch."""
    if not os.path.exists(path):
        return
    with open(path) as f:
        lines = f.read().splitlines()
    kept = lines[:1] + [ln for ln in lines[1:] if ln and int(ln.split(",", 1)[0]) <= robot_steps]
    if len(kept) != len(lines):
        def save(tmp: str) -> None:
            with open(tmp, "w") as f:
                f.write("\n".join(kept) + "\n")

        write_atomically(path, save)


def main(argv: list[str] | None = None) -> int:
    try:
        args = parse_args(argv)
    except ValueError as exc:
        print(f"train_fast: {exc}", file=sys.stderr)
        return 2
    if args.overwrite:
        for n in RUN_FILES:
            p = os.path.join(args.out, n)
            if os.path.exists(p):
                os.remove(p)
    train(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
