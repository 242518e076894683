"""Peer environments for the benchmark suite: mpe2 (through PettingZoo), VMAS (CPU) and
SuperSuit. Each import happens inside its factory, so a missing peer only skips its rows.

The VMAS diff-drive scenario is ours, built from VMAS's own parts
(``vmas.simulator.dynamics.diff_drive.DiffDrive``): ``n_agents`` differential-drive
robots with collisions, each with a random goal; observation (pos, vel, rot, goal
offset), reward minus the distance to the goal. It is the closest VMAS analogue of our
10-robot formation task.
"""

from __future__ import annotations

from typing import Any


def mpe2_parallel(name: str, n: int) -> Any:
    """``simple_spread_v3`` or ``simple_formation_v2`` with ``n`` agents, continuous actions,
    as a PettingZoo ParallelEnv that never truncates during a benchmark."""
    import importlib

    mod = importlib.import_module(f"mpe2.{name}")
    return mod.parallel_env(N=n, max_cycles=10**9, continuous_actions=True)


def diff_drive_scenario() -> Any:
    import torch
    from vmas.simulator.core import Agent, Landmark, Sphere, World
    from vmas.simulator.dynamics.diff_drive import DiffDrive
    from vmas.simulator.scenario import BaseScenario
    from vmas.simulator.utils import ScenarioUtils

    class DiffDriveGoals(BaseScenario):
        def make_world(self, batch_dim: int, device: Any, **kwargs: Any) -> World:
            self.n_agents = kwargs.pop("n_agents", 10)
            ScenarioUtils.check_kwargs_consumed(kwargs)
            world = World(batch_dim, device, x_semidim=2.0, y_semidim=2.0)
            for i in range(self.n_agents):
                world.add_agent(Agent(name=f"robot_{i}", collide=True, shape=Sphere(0.05), u_range=[1, 1],
                                      u_multiplier=[1, 1], dynamics=DiffDrive(world, integration="rk4")))
                world.add_landmark(Landmark(name=f"goal_{i}", collide=False, shape=Sphere(0.02)))
            return world

        def reset_world_at(self, env_index: int | None = None) -> None:
            ScenarioUtils.spawn_entities_randomly(self.world.agents + self.world.landmarks, self.world, env_index,
                                                  min_dist_between_entities=0.12, x_bounds=(-2, 2), y_bounds=(-2, 2))

        def reward(self, agent: Any) -> Any:
            goal = self.world.landmarks[self.world.agents.index(agent)]
            return -torch.linalg.vector_norm(agent.state.pos - goal.state.pos, dim=-1)

        def observation(self, agent: Any) -> Any:
            goal = self.world.landmarks[self.world.agents.index(agent)]
            return torch.cat([agent.state.pos, agent.state.vel, agent.state.rot, goal.state.pos - agent.state.pos],
                             dim=-1)

    return DiffDriveGoals()


def vmas_env(scenario: str, num_envs: int, n_agents: int) -> Any:
    """A VMAS env on CPU: ``"navigation"`` or ``"diff_drive"`` (ours, see module docstring)."""
    import vmas

    scen = diff_drive_scenario() if scenario == "diff_drive" else scenario
    return vmas.make_env(scen, num_envs=num_envs, device="cpu", continuous_actions=True, n_agents=n_agents,
                         seed=0, dict_spaces=False)
