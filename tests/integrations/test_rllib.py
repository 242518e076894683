"""Ray RLlib: one multi-agent PPO iteration on a local Ray instance that listens on
127.0.0.1 only and keeps its files under the test's folder; checkpoint -> policy ->
evaluation. Runs where the `rllib` extra is installed (CI's second environment)."""

import os

import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("ray.rllib")

import undulating_marl as um  # noqa: E402
from tests.integrations._loopback import beyond_loopback, ray_listeners  # noqa: E402
from undulating_marl.integrations import rllib as um_rllib  # noqa: E402

REAL_HOME = os.path.expanduser("~")  # read before any test points HOME elsewhere


@pytest.fixture
def local_ray(tmp_path, tmp_path_factory, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))  # Ray writes ~/.ray/auth_token
    # the test's temporary folders; a short one for Ray's sockets (paths < 107 bytes)
    session = tmp_path_factory.mktemp("ray")
    um_rllib.init_ray(temp_dir=str(session), num_cpus=2)
    yield tmp_path, session
    ray.shutdown()


def test_one_ppo_iteration_on_loopback_only_ray(local_ray):
    tmp, session = local_ray
    config = um_rllib.ppo_config({"max_cycles": 30, "controlled": "followers"}, num_env_runners=1,
                                 train_batch_size=300, minibatch_size=150, num_epochs=1)
    results_home = os.path.join(REAL_HOME, "ray_results")
    before = set(os.listdir(results_home)) if os.path.isdir(results_home) else set()
    algo = um_rllib.build_algo(config, str(tmp / "logs"))
    res = algo.train()
    after = set(os.listdir(results_home)) if os.path.isdir(results_home) else set()
    assert after == before, f"Ray wrote to {results_home}: {sorted(after - before)}"
    assert os.listdir(tmp / "logs"), "the algorithm's log folder should be under the test's folder"
    assert res["env_runners"]["num_env_steps_sampled"] >= 300
    listeners = ray_listeners(include_self=True)
    assert listeners, "expected Ray's processes to listen somewhere"
    bad = beyond_loopback(listeners)
    assert not bad, "Ray listens beyond loopback:\n" + "\n".join(bad)
    assert not os.path.exists(os.path.expanduser("~/.ray/auth_token")) or \
        os.path.expanduser("~").startswith(str(tmp))
    path = algo.save(str(tmp / "ckpt")).checkpoint.path
    algo.stop()
    assert any(p.startswith("session_") for p in os.listdir(session))  # session files where we said

    # the checkpoint as a policy through the PettingZoo interface
    pol = um_rllib.RLlibPolicy(path, mapping="shared")
    env = um.parallel_env(max_cycles=5, controlled="followers")
    obs, _ = env.reset(seed=0)
    acts = pol(obs)
    assert set(acts) == set(env.agents)
    assert all(env.action_space(a).contains(x) for a, x in acts.items())
    env.step(acts)
    # ... and through an evaluation episode on a field where robots topple: it answers for env.agents only
    from undulating_marl.tools.measures import run_episode

    steep = {"max_cycles": 120, "terrain": "procedural", "terrain_params": {"seed": 3, "steepness": 40.0}}
    ep = run_episode(steep, f"rllib:{path}", seed=0)
    # whether this one-iteration policy topples a robot depends on its (unseeded) training;
    # the episode must run to its end either way
    assert ep["steps"] == 120, ep["steps"]
    # and with agents gone, the policy answers for the ones still there only
    live = ["robot_2", "robot_5", "robot_7"]
    part = pol.act(live, {a: obs[a] for a in live})
    assert list(part) == live and all(env.action_space(a).contains(x) for a, x in part.items())


def test_mappings_and_errors():
    assert um_rllib.policy_mapping("shared", ["robot_0", "robot_1"])[0] == {"shared"}
    policies, fn = um_rllib.policy_mapping("leader_followers", ["robot_0", "robot_1"])
    assert policies == {"leader", "followers"} and fn("robot_0") == "leader" and fn("robot_3") == "followers"
    with pytest.raises(ValueError, match="leader"):
        um_rllib.policy_mapping("leader_followers", ["robot_1", "robot_2"])
    with pytest.raises(ValueError, match="mapping"):
        um_rllib.policy_mapping("per_robot", ["robot_0"])
    with pytest.raises(ValueError, match="no RLlib checkpoint"):
        um_rllib.RLlibPolicy("/nonexistent/ckpt")


def test_a_session_folder_too_deep_for_rays_sockets_is_refused_by_name(tmp_path):
    deep = tmp_path / ("x" * 60) / "ray"
    with pytest.raises(ValueError, match="too deep for its sockets"):
        um_rllib.init_ray(temp_dir=str(deep))
    assert not ray.is_initialized()
