"""Ray RLlib route: our ParallelEnv in RLlib's multi-agent PPO, on one machine or a cluster.

    from undulating_marl.integrations import rllib as um_rllib
    um_rllib.init_ray()                                   # local, loopback only
    algo = um_rllib.build_algo(um_rllib.ppo_config({"max_cycles": 300}, mapping="shared"), "runs/rllib/logs")
    algo.train()

The env goes through RLlib's own wrapper, ``ray.rllib.env.wrappers.pettingzoo_env.
ParallelPettingZooEnv``: it handles agents that leave mid-episode (toppled robots) and
our nested infos. What it falls short on: its ``render()`` passes an argument that
PettingZoo's ``render()`` does not take, so do not render through it (render the
PettingZoo env itself). Nothing else of ours was needed.

Policy mapping (``mapping``): ``"shared"``, one policy for every robot (parameter
sharing), or ``"leader_followers"``, the leader (``robot_0``) and the followers each with
their own.

Ray is started on loopback only by :func:`init_ray` (every port on 127.0.0.1, no
dashboard) with its session files under ``temp_dir``; give ``address`` (or set
``RAY_ADDRESS``) to join an existing cluster instead. Ray 2.60 also writes an auth token
to ``~/.ray/``: point ``HOME`` elsewhere to keep it out of your home folder. Build the
algorithm with :func:`build_algo` to keep its log folder out of ``~/ray_results``.

Needs the ``rllib`` extra: ``pip install torch==2.13.0`` first on CPU machines, then
``pip install 'undulating_marl[rllib]'`` (``ray[rllib]`` 2.60 pins gymnasium 1.2.2; the
package is tested on it).
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from undulating_marl.core._validation import check_int
from undulating_marl.envs.formation_v3 import parallel_env
from undulating_marl.policies.policies import Policy

try:
    import ray
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env
except ImportError as exc:  # pragma: no cover - depends on the install
    raise ImportError("undulating_marl.integrations.rllib needs Ray RLlib: pip install torch==2.13.0 && "
                      "pip install 'undulating_marl[rllib]'") from exc

__all__ = ["ENV_NAME", "MAPPINGS", "register", "init_ray", "local_cluster", "policy_mapping", "ppo_config",
           "build_algo", "runner_report", "RLlibPolicy"]

ENV_NAME = "undulating_formation"
MAPPINGS = ("shared", "leader_followers")


class _CountingEnv(ParallelPettingZooEnv):
    """RLlib's own wrapper, counting the env steps this copy took (for :func:`runner_report`)."""

    env_steps = 0

    def step(self, action_dict: dict[str, Any]) -> Any:
        self.env_steps += 1
        return super().step(action_dict)


def _make_env(config: dict[str, Any]) -> ParallelPettingZooEnv:
    return _CountingEnv(parallel_env(**dict(config)))


def _runner_info(runner: Any) -> dict[str, Any]:
    envs = getattr(runner.env, "envs", None) or [runner.env]
    return {"node_id": ray.get_runtime_context().get_node_id(), "node_ip": ray.util.get_node_ip_address(),
            "pid": os.getpid(), "num_envs": len(envs),
            "env_steps": int(sum(getattr(e.unwrapped, "env_steps", 0) for e in envs))}


def runner_report(algo: Any) -> list[dict[str, Any]]:
    """Per env runner of ``algo``: the Ray node it ran on (id and IP), its process, how
    many envs it steps and how many env steps they took so far. The remote runners where
    there are any, else the driver's own (``num_env_runners=0``)."""
    group = algo.env_runner_group
    remote = group.num_remote_env_runners() > 0
    return list(group.foreach_env_runner(_runner_info, local_env_runner=not remote))


def register(name: str = ENV_NAME) -> str:
    """Register the env with Ray under ``name``; its ``env_config`` is the settings dict."""
    register_env(name, _make_env)
    return name


def init_ray(address: str | None = None, temp_dir: str | None = None, num_cpus: int | None = None,
             **kwargs: Any) -> Any:
    """Start Ray locally on 127.0.0.1 (no dashboard), or join ``address`` / ``RAY_ADDRESS``."""
    address = address or os.environ.get("RAY_ADDRESS")
    if address:
        return ray.init(address=address, **kwargs)
    # Ray binds its servers to the node's network address unless it treats the machine as
    # a single-node (Windows/macOS-style) install; this flag, read by Ray's own processes
    # from the environment and by this one from its constants, keeps every port on
    # 127.0.0.1 (checked with `ss -ltnp` in tests/integrations/test_rllib.py).
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    from ray._private import ray_constants

    ray_constants.ENABLE_RAY_CLUSTER = False
    opts: dict[str, Any] = {"include_dashboard": False, "_node_ip_address": "127.0.0.1", "num_cpus": num_cpus,
                            "log_to_driver": False}
    if temp_dir is not None:
        opts["_temp_dir"] = _check_session_folder(
            temp_dir, "give a shorter one (train_rllib.py --temp-dir /tmp/ray, or a shorter --out)")
    opts.update(kwargs)
    return ray.init(**opts)


#: The longest path Ray puts under its session folder, a Unix socket:
#: ``/session_<date>_<time>_<us>_<pid>/sockets/plasma_store``. A socket path has at most 107 bytes.
_SOCKET_TAIL = len("/session_2026-12-15_01-21-26_807400_4194304/sockets/plasma_store")


def _check_session_folder(folder: str | os.PathLike, hint: str) -> str:
    """``folder`` as an absolute path, refused by name if Ray's sockets under it would be
    too long (fail here, not deep inside Ray)."""
    folder = os.path.abspath(os.fspath(folder))
    longest = len(folder) + _SOCKET_TAIL
    if longest > 107:
        raise ValueError(f"Ray's session folder {folder!r} is too deep for its sockets ({longest} > 107 bytes): "
                         + hint)
    return folder


@contextlib.contextmanager
def local_cluster(root: str | os.PathLike, num_nodes: int = 2, cpus_per_node: int = 1) -> Iterator[Any]:
    """A Ray cluster of ``num_nodes`` nodes on this machine, every port on 127.0.0.1: the
    cluster route (``train_rllib.py --address``) tried without a cluster. Yields Ray's
    ``ray.cluster_utils.Cluster``; its ``address`` is what a driver joins.

    Token authentication is on, as Ray 2.60 makes it for a new cluster, with the token at
    ``<root>/auth_token``. While the block runs, this process's environment points Ray's
    processes, and drivers started from it, at that token and at ``<root>`` for session
    files (keep ``root`` short: Ray's socket paths have at most 107 bytes); it is
    restored, and the cluster shut down, at the end."""
    from ray._private import ray_constants
    from ray._raylet import AuthenticationTokenLoader, Config
    from ray.cluster_utils import Cluster

    check_int("local_cluster", "num_nodes", num_nodes, minimum=1)
    check_int("local_cluster", "cpus_per_node", cpus_per_node, minimum=1)
    root = os.path.abspath(os.fspath(root))
    session = _check_session_folder(os.path.join(root, "ray"), "give a shorter root, e.g. a folder of "
                                    "tempfile.mkdtemp(dir='/tmp')")
    os.makedirs(session, exist_ok=True)
    token = os.path.join(root, "auth_token")
    if not os.path.exists(token):
        with open(token, "w") as f:
            f.write(secrets.token_hex(32))
    env = {"RAY_TMPDIR": root, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_AUTH_MODE": "token",
           "RAY_AUTH_TOKEN_PATH": token}
    saved = {k: os.environ.get(k) for k in (*env, "RAY_AUTH_TOKEN")}
    saved_flag = ray_constants.ENABLE_RAY_CLUSTER
    os.environ.update(env)
    os.environ.pop("RAY_AUTH_TOKEN", None)
    # Ray caches the auth mode and the token per process; reset both, as its own
    # reset_auth_token_state does, so that an earlier ray.init here does not leak in.
    Config.initialize("")
    AuthenticationTokenLoader.instance().reset_cache()
    ray_constants.ENABLE_RAY_CLUSTER = False  # loopback only, as init_ray
    node = {"num_cpus": cpus_per_node, "node_ip_address": "127.0.0.1", "temp_dir": session}
    cluster = None
    try:
        cluster = Cluster(initialize_head=True, head_node_args={**node, "include_dashboard": False},
                          shutdown_at_exit=True)
        for _ in range(num_nodes - 1):
            cluster.add_node(**node)
        cluster.wait_for_nodes()
        yield cluster
    finally:
        if cluster is not None:
            cluster.shutdown()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        ray_constants.ENABLE_RAY_CLUSTER = saved_flag
        Config.initialize("")
        AuthenticationTokenLoader.instance().reset_cache()


def policy_mapping(mapping: str, agents: list[str]) -> tuple[set[str], Any]:
    """The policy ids and the mapping function for ``mapping`` (see the module docstring)."""
    if mapping not in MAPPINGS:
        raise ValueError(f"mapping must be one of {MAPPINGS}, got {mapping!r}")
    if mapping == "shared":
        return {"shared"}, _map_shared
    if "robot_0" not in agents:
        raise ValueError("mapping 'leader_followers' needs the leader as an agent (controlled='all')")
    return {"leader", "followers"}, _map_leader_followers


def _map_shared(agent_id: str, *args: Any, **kwargs: Any) -> str:
    return "shared"


def _map_leader_followers(agent_id: str, *args: Any, **kwargs: Any) -> str:
    return "leader" if agent_id == "robot_0" else "followers"


def ppo_config(settings: dict[str, Any], mapping: str = "shared", num_env_runners: int = 1,
               num_envs_per_env_runner: int = 1, train_batch_size: int = 4000, minibatch_size: int = 500,
               num_epochs: int = 5, lr: float = 3e-4, gamma: float = 0.98, hidden: tuple[int, ...] = (64, 64),
               seed: int | None = 0) -> Any:
    """An RLlib ``PPOConfig`` for multi-agent PPO on ``parallel_env(**settings)``."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    agents = parallel_env(**settings).possible_agents  # bad settings fail here, named
    policies, fn = policy_mapping(mapping, agents)
    name = register()
    return (
        PPOConfig()
        .environment(name, env_config=dict(settings))
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=num_envs_per_env_runner)
        .multi_agent(policies=policies, policy_mapping_fn=fn)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={p: RLModuleSpec() for p in policies}),
                   model_config=DefaultModelConfig(fcnet_hiddens=list(hidden)))
        .training(train_batch_size_per_learner=train_batch_size, minibatch_size=minibatch_size,
                  num_epochs=num_epochs, lr=lr, gamma=gamma)
        .debugging(seed=seed)
    )


def build_algo(config: Any, logdir: str) -> Any:
    """``config.build_algo()`` with the algorithm's log folder under ``logdir``.

    A Ray Tune ``Trainable`` built outside Tune makes its log folder in
    ``~/ray_results`` (a path fixed when Ray is imported, so pointing ``HOME`` elsewhere
    later does not move it); this builds it under ``logdir`` instead, so nothing is
    written to the user's home.
    """
    from ray.tune.trainable import trainable as tune_trainable

    os.makedirs(logdir, exist_ok=True)
    before = tune_trainable.DEFAULT_STORAGE_PATH
    tune_trainable.DEFAULT_STORAGE_PATH = os.path.abspath(logdir)
    try:
        return config.build_algo()
    finally:
        tune_trainable.DEFAULT_STORAGE_PATH = before


class RLlibPolicy(Policy):
    """A saved RLlib checkpoint as a policy over the PettingZoo env's observation dicts
    (deterministic: the mean of the action distribution, clipped to the action space).
    It acts for ``env.agents`` (see :class:`~undulating_marl.policies.policies.Policy`).

    Restoring a checkpoint unpickles it, which runs code it holds: load only
    checkpoints you trust."""

    def __init__(self, checkpoint: str, mapping: str | None = None, env: Any = None):
        import json

        from ray.rllib.core.rl_module.rl_module import RLModule

        super().__init__(env)
        path = os.path.abspath(checkpoint)
        if not os.path.isdir(path):
            raise ValueError(f"no RLlib checkpoint folder at {checkpoint!r}")
        meta_path = os.path.join(path, "undulating_marl.json")
        meta = json.load(open(meta_path)) if os.path.exists(meta_path) else {}
        self.mapping = mapping or meta.get("mapping", "shared")
        base = os.path.join(path, "learner_group", "learner", "rl_module")
        if not os.path.isdir(base):
            raise ValueError(f"{checkpoint!r} is not an RLlib (new API stack) algorithm checkpoint")
        self.modules = {p: RLModule.from_checkpoint(os.path.join(base, p)) for p in os.listdir(base)
                        if os.path.isdir(os.path.join(base, p))}
        self.name = os.path.basename(path.rstrip("/"))

    def _policy_of(self, agent: str) -> str:
        return _map_shared(agent) if self.mapping == "shared" else _map_leader_followers(agent)

    def act(self, agents: list[str], observations: Mapping[str, Any]) -> dict[str, Any]:
        import torch

        out: dict[str, Any] = {}
        by_policy: dict[str, list[str]] = {}
        for a in agents:
            by_policy.setdefault(self._policy_of(a), []).append(a)
        for pid, names in by_policy.items():
            obs = torch.as_tensor(np.stack([observations[a] for a in names]))
            with torch.no_grad():
                res = self.modules[pid].forward_inference({"obs": obs})
            logits = res["action_dist_inputs"].numpy()
            mean = np.clip(logits[:, : logits.shape[1] // 2], -1.0, 1.0).astype(np.float32)
            for i, a in enumerate(names):
                out[a] = mean[i]
        return out
