"""MAPPO on the natively batched TorchRL env, in the structure of TorchRL's multi-agent
PPO tutorial (``tutorials/sphinx-tutorials/multiagent_ppo.py``), with a centralised
critic on the global state and finished robots masked out of the loss.

    python baselines/train_mappo_torchrl.py --task gather --frames 2000000 --out runs/mappo

What differs from the tutorial, and why:

* the env is :class:`undulating_marl.integrations.torchrl_native.FormationTorchRLEnv`
  (one batched core, ``batch_size=[num_envs]``), group ``"robots"``;
* the critic is centralised on ``state()`` (the env's global state, one MLP to a value
  per robot) rather than on the concatenated observations;
* robots leave their episode early (a toppled robot, ``topple="terminate"``): their
  steps are still in the batch, marked by ``("robots", "mask")`` False. The loss is
  computed per element (``reduction="none"``) and averaged over the robots that were in
  their episode (``masked_mean`` below), so a finished robot's frozen steps neither
  train the policy nor the critic. Per-robot ``done``/``terminated`` keys come from the
  env itself, so GAE stops at each robot's own end.

Outputs under ``--out``: ``learning_curve.csv`` (per batch: frames, mean reward per
robot-step, episodes ended, their success rate, seconds, robot-steps, and their mean
episode return per robot: the last three are the columns IPPO's curve has too, so
``undulating_marl.tools.curves`` plots both algorithms on the same axes), ``timing.json``, ``policy.pt``
(the actor's state dict), ``policy_net.pt`` (its network with its sizes, for
:func:`load_actor`). ``--time-budget`` stops after that many seconds of wall clock.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import numpy as np
import torch
from torch import nn

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` over the entries where ``mask`` (broadcast to ``x``) is True."""
    m = mask.to(x.dtype)
    while m.dim() < x.dim():
        m = m.unsqueeze(-1)
    m = m.expand_as(x)
    return (x * m).sum() / m.sum().clamp_min(1.0)


def build_policy_net(obs_dim: int, n_agents: int) -> nn.Module:
    """The actor's network: a shared MLP per robot to (loc, scale) of 2 actions."""
    from tensordict.nn import NormalParamExtractor
    from torchrl.modules import MultiAgentMLP

    return nn.Sequential(
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=2 * 2, n_agents=n_agents, centralized=False,
                      share_params=True, depth=2, num_cells=64, activation_class=nn.Tanh),
        NormalParamExtractor())


#: Bounds on a ``policy_net.pt``'s header, checked before a network is built from it.
MAX_OBS_DIM = 100_000
MAX_AGENTS = 10_000


def load_actor(path: str) -> Any:
    """``act(obs) -> actions``: the deterministic policy (tanh of the mean) of a run's
    ``policy_net.pt``, for observations (B, m, obs) as numpy.

    The file is read with ``torch.load(weights_only=True)``: tensors, numbers and strings
    only, so a file that pickles code is refused (``ValueError``) instead of running it.
    So is any file that is not a ``policy_net.pt`` of this script: unreadable, a header
    out of bounds, or weights whose names, shapes or dtypes are not the actor's."""
    import pickle

    if not isinstance(path, (str, os.PathLike)) or not os.path.isfile(path):
        raise ValueError(f"{path!r}: no policy_net.pt file there")
    try:
        saved = torch.load(path, weights_only=True, map_location="cpu")
    except (pickle.UnpicklingError, RuntimeError, EOFError, KeyError, OSError, ValueError, TypeError,
            AttributeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else ""
        raise ValueError(f"{path}: not a policy_net.pt of train_mappo_torchrl.py that loads as weights only "
                         f"({type(exc).__name__}: {first})") from exc
    if not isinstance(saved, dict) or not isinstance(saved.get("state_dict"), dict):
        raise ValueError(f"{path}: not a policy_net.pt of train_mappo_torchrl.py (no 'state_dict' entry)")
    for key, top in (("obs_dim", MAX_OBS_DIM), ("n_agents", MAX_AGENTS)):
        v = saved.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= top:
            raise ValueError(f"{path}: its {key!r} entry must be an integer in [1, {top}], got {v!r}")
    net = build_policy_net(saved["obs_dim"], saved["n_agents"])
    want = net.state_dict()
    got = saved["state_dict"]
    if set(got) != set(want):
        raise ValueError(f"{path}: its weights do not fit the actor network: names "
                         f"{sorted(set(got) ^ set(want))[:4]} differ")
    for name, ref in want.items():
        t = got[name]
        if not isinstance(ref, torch.Tensor):  # older torchrl also stores a batch size and a device
            if t != ref:
                raise ValueError(f"{path}: its weights do not fit the actor network: {name} is {t!r}, the "
                                 f"network's is {ref!r}")
            continue
        if not isinstance(t, torch.Tensor) or tuple(t.shape) != tuple(ref.shape) or not t.is_floating_point():
            shape = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
            raise ValueError(f"{path}: its weights do not fit the actor network: {name} is {shape} "
                             f"{getattr(t, 'dtype', '')}, the network's is {tuple(ref.shape)} {ref.dtype}")
        if not torch.isfinite(t).all():
            raise ValueError(f"{path}: its weight {name} holds NaN or inf")
    try:
        net.load_state_dict(got)
    except (RuntimeError, ValueError, KeyError) as exc:  # torch's error, or tensordict's (older torchrl)
        raise ValueError(f"{path}: its weights do not fit the actor network: {str(exc).splitlines()[0]}") from exc
    net.eval()

    def act(obs: Any) -> Any:
        with torch.no_grad():
            loc, _ = net(torch.as_tensor(obs, dtype=torch.float32))
        return torch.tanh(loc).numpy()

    return act


class CentralCritic(nn.Module):
    """Global state (..., S) -> a value per robot (..., m, 1): MAPPO's centralised critic."""

    def __init__(self, state_size: int, n_agents: int, cells: int = 128):
        super().__init__()
        self.n_agents = n_agents
        self.net = nn.Sequential(nn.Linear(state_size, cells), nn.Tanh(), nn.Linear(cells, cells), nn.Tanh(),
                                 nn.Linear(cells, n_agents))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.net(state).unsqueeze(-1)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="gather", help="a task of undulating_marl.envs.tasks (its train split)")
    ap.add_argument("--num-envs", type=int, default=256, help="environments in the batched env")
    ap.add_argument("--frames", type=int, default=2_000_000, help="environment steps x num_envs... in frames "
                    "(one frame = one environment step of every robot)")
    ap.add_argument("--frames-per-batch", type=int, default=256 * 32)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--minibatch", type=int, default=2048, help="frames per minibatch")
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--gamma", type=float, default=0.98)
    ap.add_argument("--lmbda", type=float, default=0.95)
    ap.add_argument("--clip", type=float, default=0.2)
    ap.add_argument("--entropy", type=float, default=1e-4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-budget", type=float, default=0.0, help="stop after this many seconds (0: no limit)")
    ap.add_argument("--out", default="runs/mappo")
    ap.add_argument("--overwrite", action="store_true", help="replace a run already in --out")
    ap.add_argument("--env", default="{}", help="EnvConfig settings over the task's, as JSON")
    from undulating_marl.tools.plugins import add_import_argument

    add_import_argument(ap)
    ap.add_argument("--wandb", default="", help="Weights & Biases project to log to; empty: off (extra 'wandb')")
    ap.add_argument("--wandb-mode", default="online", choices=("online", "offline", "disabled"))
    args = ap.parse_args(argv)
    try:
        check_args(args)
    except ValueError as exc:
        ap.error(str(exc))
    return args


#: What a run writes into ``--out``: a folder holding any of them is refused without ``--overwrite``.
RUN_FILES = ("learning_curve.csv", "timing.json", "policy.pt", "policy_net.pt")


class EpisodeReturns:
    """Each robot's return over its episode, summed across the collector's batches (an
    episode spans several): ``add`` takes one batch's (B, T, m) rewards and masks and
    (B, T) done flags and returns the episodes that ended in it, each as the mean over
    its robots of their returns. The same quantity as IPPO's curve (SB3's per-slot
    episode return, averaged over slots), so both algorithms share one axis."""

    def __init__(self, num_envs: int, n_agents: int):
        self.running = torch.zeros(num_envs, n_agents)

    def add(self, reward: Any, mask: Any, done: Any) -> list[float]:
        ended: list[float] = []
        reward = torch.where(mask, reward, torch.zeros_like(reward))  # a robot out of its episode earns nothing
        for t in range(reward.shape[1]):
            self.running += reward[:, t]
            d = done[:, t]
            if d.any():
                ended += self.running[d].mean(dim=-1).tolist()
                self.running[d] = 0.0
        return ended


def check_args(args: argparse.Namespace) -> None:
    """Refuse bad arguments before any set-up, by the rules of ``train_ppo.py``
    (``ValueError`` naming the flag)."""
    import math

    from undulating_marl.tools.report import check_out_path

    for name in ("num_envs", "frames", "frames_per_batch", "epochs", "minibatch"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.frames_per_batch % args.num_envs:
        raise ValueError(f"--frames-per-batch ({args.frames_per_batch}) must be a multiple of --num-envs "
                         f"({args.num_envs}): the collector steps every environment the same number of times")
    if args.minibatch > args.frames_per_batch:
        raise ValueError(f"--minibatch ({args.minibatch}) must be at most --frames-per-batch "
                         f"({args.frames_per_batch})")
    for name, ok, rule in (("lr", lambda x: x > 0, "> 0"), ("gamma", lambda x: 0 < x <= 1, "in (0, 1]"),
                           ("lmbda", lambda x: 0 <= x <= 1, "in [0, 1]"), ("clip", lambda x: x > 0, "> 0"),
                           ("entropy", lambda x: x >= 0, ">= 0")):
        value = getattr(args, name)
        if not (math.isfinite(value) and ok(value)):
            raise ValueError(f"--{name} must be a finite number {rule}, got {value}")
    if args.frames < args.frames_per_batch:
        raise ValueError(f"--frames ({args.frames}) must be at least --frames-per-batch ({args.frames_per_batch}): "
                         "training runs whole batches")
    if not 0 <= args.seed < 2**63:
        raise ValueError(f"--seed must be in [0, 2**63), got {args.seed}")
    if not (args.time_budget >= 0.0 and math.isfinite(args.time_budget)):
        raise ValueError(f"--time-budget must be >= 0 seconds (0: no limit), got {args.time_budget}")
    from undulating_marl.envs.settings import parse_json_settings
    from undulating_marl.envs.tasks import task_settings
    from undulating_marl.tools.plugins import import_plugins

    import_plugins(getattr(args, "imports", []))  # a user's reward terms, before --env names their weights
    settings = task_settings(args.task, "train", **parse_json_settings(args.env))  # unknown task, bad setting
    if settings.get("action_type", "continuous") != "continuous":
        raise ValueError("--env: this MAPPO trains continuous actions (a TanhNormal policy); action_type "
                         f"{settings['action_type']!r} is not supported here")
    check_out_path(args.out)
    existing = [n for n in RUN_FILES if os.path.exists(os.path.join(args.out, n))]
    if existing and not args.overwrite:
        raise ValueError(f"--out {args.out!r} already holds a run ({', '.join(existing)}); pass --overwrite to "
                         "replace it, or another --out")


def train(args: argparse.Namespace) -> dict[str, Any]:
    from tensordict.nn import TensorDictModule
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.modules import ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    from undulating_marl.envs.tasks import task_settings
    from undulating_marl.integrations.torchrl_native import FormationTorchRLEnv

    torch.manual_seed(args.seed)
    from undulating_marl.envs.settings import parse_json_settings
    from undulating_marl.tools.plugins import import_plugins

    import_plugins(getattr(args, "imports", []))

    settings = task_settings(args.task, "train", **parse_json_settings(args.env))
    env = FormationTorchRLEnv(num_envs=args.num_envs, seed=args.seed, **settings)
    m, obs_dim = env.n_agents, env.config.obs_size
    policy_net = build_policy_net(obs_dim, m)
    policy_module = TensorDictModule(policy_net, in_keys=[("robots", "observation")],
                                     out_keys=[("robots", "loc"), ("robots", "scale")])
    policy = ProbabilisticActor(module=policy_module, spec=env.full_action_spec_unbatched["robots", "action"],
                                in_keys=[("robots", "loc"), ("robots", "scale")], out_keys=[("robots", "action")],
                                distribution_class=TanhNormal, distribution_kwargs={"low": -1.0, "high": 1.0},
                                return_log_prob=True, log_prob_key=("robots", "sample_log_prob"))
    critic = TensorDictModule(CentralCritic(env.config.state_size, m), in_keys=["state"],
                              out_keys=[("robots", "state_value")])
    collector = Collector(env, policy, frames_per_batch=args.frames_per_batch, total_frames=args.frames)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(args.frames_per_batch),
                                    sampler=SamplerWithoutReplacement(), batch_size=args.minibatch)
    loss_module = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=args.clip,
                              entropy_coeff=args.entropy, normalize_advantage=False, reduction="none")
    loss_module.set_keys(reward=("robots", "reward"), action=("robots", "action"),
                         sample_log_prob=("robots", "sample_log_prob"), value=("robots", "state_value"),
                         done=("robots", "done"), terminated=("robots", "terminated"))
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
    optim = torch.optim.Adam(loss_module.parameters(), args.lr)
    os.makedirs(args.out, exist_ok=True)
    run = None
    if args.wandb:
        try:
            import wandb
        except ImportError as exc:
            raise ImportError("--wandb needs Weights & Biases: pip install 'undulating_marl[wandb]'") from exc
        run = wandb.init(project=args.wandb, dir=args.out, mode=args.wandb_mode, config=vars(args),
                         name=os.path.basename(os.path.abspath(args.out)))
    curve = open(os.path.join(args.out, "learning_curve.csv"), "w")
    curve.write("frames,mean_reward,episodes,success_rate,seconds,robot_steps,episode_return\n")
    t0 = time.perf_counter()
    frames = 0
    stopped = "completed"
    returns = EpisodeReturns(args.num_envs, m)
    for data in collector:
        with torch.no_grad():
            loss_module.value_estimator(data, params=loss_module.critic_network_params,
                                        target_params=loss_module.target_critic_network_params)
        flat = data.reshape(-1)
        buffer.extend(flat)
        for _ in range(args.epochs):
            for _ in range(max(args.frames_per_batch // args.minibatch, 1)):
                sub = buffer.sample()
                loss = loss_module(sub)
                mask = sub["robots", "mask"]  # robots in their episode at this step
                total = (masked_mean(loss["loss_objective"], mask) + masked_mean(loss["loss_critic"], mask)
                         + masked_mean(loss["loss_entropy"], mask))
                optim.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 1.0)
                optim.step()
        collector.update_policy_weights_()
        frames += data.numel()
        done = data["next", "done"][..., 0]
        succ = data["next", "robots", "info", "success"].amax(-1)[done]
        reward = masked_mean(data["next", "robots", "reward"], data["robots", "mask"]).item()
        ended = returns.add(data["next", "robots", "reward"][..., 0], data["robots", "mask"], done)
        seconds = time.perf_counter() - t0
        curve.write(f"{frames},{reward:.5f},{int(done.sum())},"
                    f"{float(succ.float().mean()) if succ.numel() else float('nan'):.4f},{seconds:.2f},"
                    f"{frames * m},{float(np.mean(ended)) if ended else float('nan'):.4f}\n")
        curve.flush()
        if run is not None:
            run.log({"frames": frames, "mean_reward": reward, "episodes": int(done.sum()),
                     "success_rate": float(succ.float().mean()) if succ.numel() else None}, step=frames)
        if args.time_budget and seconds >= args.time_budget:
            stopped = "time_budget"
            break
    collector.shutdown()
    curve.close()
    seconds = time.perf_counter() - t0
    torch.save(policy.state_dict(), os.path.join(args.out, "policy.pt"))
    torch.save({"state_dict": policy_net.state_dict(), "obs_dim": obs_dim, "n_agents": m, "task": args.task},
               os.path.join(args.out, "policy_net.pt"))
    timing = {"frames": frames, "timesteps": frames * m, "seconds": seconds,
              "timesteps_per_s": frames * m / max(seconds, 1e-9), "stopped": stopped, "task": args.task,
              "imports": list(getattr(args, "imports", []))}
    with open(os.path.join(args.out, "timing.json"), "w") as f:
        json.dump(timing, f, indent=2)
    if run is not None:
        run.summary.update(timing)
        run.finish()
    print(f"trained {frames:,} frames ({frames * m:,} robot-steps) in {seconds:.0f} s "
          f"({timing['timesteps_per_s']:,.0f} robot-steps/s, {stopped}); {args.out}")
    return timing


def main(argv: list[str] | None = None) -> int:
    train(parse_args(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
