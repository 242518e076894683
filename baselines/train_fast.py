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

Outputs under ``--out``: ``learning_curve.csv`` (per batch: robot-steps, episodes ended,
their episode return per robot and success rate, seconds: the columns both other
scripts write, for ``undulating_marl.tools.curves``), ``timing.json`` (robot-steps,
seconds, rate, why it stopped), ``policy_net.pt`` (the actor's weights and sizes, read
with ``weights_only=True`` by :func:`load_actor`) and ``checkpoint.pt`` (everything needed
to continue: ``--resume`` carries on from it to ``--robot-steps``). Deterministic for a
seed on one machine (torch's and the env's generators are seeded, and saved in the
checkpoint). ``--time-budget`` stops after that many seconds, at the end of a batch.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Any

import numpy as np
import torch
from torch import nn

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

#: What a run writes into ``--out`` (a folder holding any of them is refused without --overwrite or --resume).
RUN_FILES = ("learning_curve.csv", "timing.json", "policy_net.pt", "checkpoint.pt")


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
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--time-budget", type=float, default=0.0, help="stop after this many seconds (0: no limit)")
    ap.add_argument("--env", default="{}", help="EnvConfig settings over the task's, as JSON")
    ap.add_argument("--out", default="runs/fast")
    ap.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    ap.add_argument("--resume", action="store_true",
                    help="continue the run in --out from its checkpoint.pt (unpickled: it holds the env's state; resume "
                         "only runs you made)")
    args = ap.parse_args(argv)
    check_args(args)
    return args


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
    check_out_path(args.out)
    existing = [n for n in RUN_FILES if os.path.exists(os.path.join(args.out, n))]
    if args.resume and args.overwrite:
        raise ValueError("--resume continues the run in --out; --overwrite would delete it: give one of them")
    if args.resume and not os.path.exists(os.path.join(args.out, "checkpoint.pt")):
        raise ValueError(f"--resume: no checkpoint.pt in {args.out!r}")
    if existing and not (args.overwrite or args.resume):
        raise ValueError(f"--out {args.out!r} already holds a run ({', '.join(existing)}); pass --resume to continue "
                         "it, --overwrite to replace it, or another --out")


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
        vec._obs = obs_np = ck["obs"]
        done_steps, elapsed = ck["robot_steps"], ck["seconds"]
    mode = "a" if args.resume else "w"
    curve = open(os.path.join(args.out, "learning_curve.csv"), mode)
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

    def value_of(o: np.ndarray, s: np.ndarray | None) -> torch.Tensor:
        with torch.inference_mode():
            return critic(torch.from_numpy(s)) if args.algo == "mappo" else critic(torch.from_numpy(o))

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
        if args.time_budget and seconds >= args.time_budget and done_steps < args.robot_steps:
            stopped = "time_budget"
            break
    curve.close()
    seconds = time.perf_counter() - t0
    torch.save({"actor": actor.state_dict(), "critic": critic.state_dict(), "optim": optim.state_dict(),
                "torch_rng": torch.get_rng_state(), "world": vec.world.current, "env_rng": vec.world.rng,
                "episode_returns": vec.episode_returns, "episode_lengths": vec.episode_lengths, "obs": obs_np,
                "robot_steps": done_steps, "seconds": seconds}, ckpt_path)
    torch.save({"state_dict": actor.state_dict(), "obs_dim": d_pol, "n_agents": m, "task": args.task,
                "open_loop": open_loop, "max_cycles": int(vec.config.max_cycles)},
               os.path.join(args.out, "policy_net.pt"))
    timing = {"robot_steps": done_steps, "timesteps": done_steps, "seconds": seconds,
              "timesteps_per_s": done_steps / max(seconds, 1e-9), "stopped": stopped, "task": args.task,
              "algo": args.algo, "open_loop": open_loop, "num_envs": b, "steps": t_steps, "epochs": args.epochs, "minibatch": args.minibatch}
    with open(os.path.join(args.out, "timing.json"), "w") as f:
        json.dump(timing, f, indent=2)
    print(f"trained {done_steps:,} robot-steps in {seconds:.0f} s ({timing['timesteps_per_s']:,.0f} robot-steps/s, "
          f"{stopped}); {args.out}")
    return timing


def load_actor(path: str) -> Any:
    """``act(obs, steps=None) -> actions``: the deterministic policy (tanh of the mean) of
    a run's ``policy_net.pt``, for observations (B, m, obs) as numpy; an open-loop run's
    policy reads only ``steps`` (B,), each environment's steps since its reset. Read with
    ``weights_only=True`` (no code in the file runs). ``act.open_loop`` says which."""
    data = torch.load(path, weights_only=True)
    actor = Actor(int(data["obs_dim"]))
    actor.load_state_dict(data["state_dict"])
    actor.eval()
    open_loop = bool(data.get("open_loop", False))
    m, max_cycles = int(data["n_agents"]), int(data.get("max_cycles", 1))

    def act(obs: np.ndarray, steps: np.ndarray | None = None) -> np.ndarray:
        if open_loop:
            if steps is None:
                raise ValueError(f"{path!r} is an open-loop policy: give each environment's steps since its reset")
            x = open_loop_features(np.asarray(steps), max_cycles, m)
        else:
            x = np.asarray(obs, np.float32)
        with torch.no_grad():
            loc, _ = actor(torch.as_tensor(x))
        return torch.tanh(loc).numpy()

    act.open_loop = open_loop  # type: ignore[attr-defined]
    return act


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
