"""The README's cluster route, tested as a cluster: a two-node Ray cluster on this machine
(Ray's own ``ray.cluster_utils.Cluster``, both nodes on 127.0.0.1, one CPU each, no
dashboard), ``baselines/train_rllib.py --address ...`` with an env runner on each node;
both nodes must have sampled, and every port Ray listened on must be on loopback. The
cluster uses token authentication (Ray 2.60's default), the token in the test's folder.
Runs where the `rllib` extra is installed (CI's second environment)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("ray.rllib")

from tests.integrations._loopback import beyond_loopback, ray_listeners  # noqa: E402
from undulating_marl.integrations import rllib as um_rllib  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
@pytest.fixture
def two_node_cluster(tmp_path_factory, monkeypatch):
    root = tmp_path_factory.mktemp("rc")  # short: Ray's socket paths must stay < 107 bytes
    monkeypatch.setenv("HOME", str(root / "home"))  # keep Ray's ~/.ray out of the real home
    with um_rllib.local_cluster(root, num_nodes=2) as cluster:
        yield cluster, root


def test_local_cluster_refuses_bad_arguments_by_name(tmp_path):
    with pytest.raises(ValueError, match="num_nodes"):
        um_rllib.local_cluster(tmp_path, num_nodes=0).__enter__()
    with pytest.raises(ValueError, match="too deep"):
        um_rllib.local_cluster(tmp_path / ("x" * 50)).__enter__()


def test_train_rllib_samples_on_both_nodes_of_a_loopback_cluster(two_node_cluster):
    cluster, root = two_node_cluster
    node_ids = {cluster.head_node.node_id, *(n.node_id for n in cluster.worker_nodes)}
    assert len(node_ids) == 2
    out_dir = root / "run"
    run = subprocess.run([sys.executable, str(ROOT / "baselines" / "train_rllib.py"), "--address", cluster.address,
                          "--num-env-runners", "2", "--iterations", "1", "--train-batch-size", "200",
                          "--minibatch-size", "100", "--num-epochs", "1", "--env", '{"max_cycles": 30}',
                          "--out", str(out_dir)], capture_output=True, text=True, timeout=300, env=os.environ)
    assert run.returncode == 0, run.stderr[-3000:]
    listeners = ray_listeners()  # the cluster's servers, and the runners' agents started for the run
    assert listeners, "found no Ray process listening: the check would pass vacuously"
    assert not beyond_loopback(listeners), listeners
    runners = json.loads((out_dir / "runners.json").read_text())
    assert len(runners) == 2
    assert {r["node_id"] for r in runners} == node_ids  # one env runner on each node ...
    assert all(r["env_steps"] > 0 for r in runners)  # ... and each sampled
    assert "env runners: 2 on 2 node(s)" in run.stdout
    assert (out_dir / "checkpoint_00001" / "undulating_marl.json").exists()
