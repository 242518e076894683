"""Multi-agent PPO with Ray RLlib on a named task, on this machine or a Ray cluster.

    python baselines/train_rllib.py --iterations 50 --out runs/rllib              # local Ray
    RAY_ADDRESS=ray://head:10001 python baselines/train_rllib.py --num-env-runners 32 \\
        --num-envs-per-env-runner 8 --out /shared/runs/rllib                       # a cluster

Locally Ray listens on 127.0.0.1 only, with its session files under ``--temp-dir``.
With ``--address`` (or ``RAY_ADDRESS``) it joins that cluster instead and the env runners
spread over its nodes; every node needs this package installed (``pip install
'undulating_marl[rllib]'``). Writes to ``--out``: ``config.json`` (arguments, env
settings, versions), ``progress.csv`` (per iteration: env steps, timesteps/s, mean
return), ``runners.json`` (each env runner's
node, process and env steps), and a checkpoint per ``--checkpoint-every`` iterations plus the final one,
each with ``undulating_marl.json`` so that ``undulating-marl evaluate --policies
rllib:<checkpoint>`` can load it. Also ``undulating-marl train-rllib``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                 epilog="Warning: an RLlib checkpoint is unpickled when it is restored or "
                                        "evaluated (rllib:<folder>), which runs code it holds; load only "
                                        "checkpoints you trust.")
    ap.add_argument("--task", default="paper_gather",
                    help="a task (undulating_marl.envs.tasks): a suite task on its train split or a paper task")
    ap.add_argument("--scenario", default=None,
                    help="deprecated (goes in 1.0): a former scenario, i.e. the paper task it is now (gathering = "
                         "paper_gather, gathering_all = paper_gather_lead, mission = paper_mission)")
    ap.add_argument("--env", default="{}", help="EnvConfig settings over the task's, as JSON")
    ap.add_argument("--mapping", default="shared", choices=("shared", "leader_followers"),
                    help="one policy for all robots, or leader and followers separately (needs a task where every robot is an agent, e.g. paper_gather_lead)")
    ap.add_argument("--iterations", type=int, default=20, help="RLlib training iterations")
    ap.add_argument("--num-env-runners", type=int, default=1, help="env runner actors (0: sample in the driver)")
    ap.add_argument("--num-envs-per-env-runner", type=int, default=8,
                    help="envs each runner steps (RLlib loops over them; batches the policy over them)")
    ap.add_argument("--train-batch-size", type=int, default=4000, help="env steps per iteration")
    ap.add_argument("--minibatch-size", type=int, default=500)
    ap.add_argument("--num-epochs", type=int, default=5)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--address", default=None, help="an existing Ray cluster (default: RAY_ADDRESS, else local)")
    ap.add_argument("--num-cpus", type=int, default=None, help="CPUs for a local Ray instance")
    ap.add_argument("--temp-dir", default=None, help="local Ray's session folder (default: <out>/ray)")
    ap.add_argument("--checkpoint-every", type=int, default=10, help="iterations between checkpoints")
    ap.add_argument("--out", default="runs/rllib", help="output folder (must not hold a run)")
    args = ap.parse_args(argv)
    from undulating_marl.envs.scenarios import scenario_task
    from undulating_marl.envs.settings import parse_json_settings
    from undulating_marl.envs.tasks import task_settings

    try:
        task = args.task
        if args.scenario is not None:
            if task != "paper_gather":
                raise ValueError("give --task or --scenario (deprecated), not both")
            task = scenario_task(args.scenario, "--scenario")
        settings = task_settings(task, **parse_json_settings(args.env))
        if args.iterations < 1 or args.num_env_runners < 0 or args.num_envs_per_env_runner < 1:
            raise ValueError("--iterations and --num-envs-per-env-runner must be >= 1, --num-env-runners >= 0")
    except ValueError as exc:
        print(f"train_rllib: {exc}", file=sys.stderr)
        return 2
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        print(f"train_rllib: --out {args.out!r} is a file, not a folder", file=sys.stderr)
        return 2
    held = [n for n in ("config.json", "progress.csv") if os.path.exists(os.path.join(args.out, n))]
    if held or (os.path.isdir(args.out) and any(n.startswith("checkpoint_") for n in os.listdir(args.out))):
        print(f"train_rllib: {args.out} already holds a run; choose another --out", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)

    import ray

    from undulating_marl.integrations import rllib as um_rllib

    temp_dir = args.temp_dir or os.path.join(args.out, "ray")
    um_rllib.init_ray(address=args.address, temp_dir=temp_dir, num_cpus=args.num_cpus)
    try:
        config = um_rllib.ppo_config(settings, mapping=args.mapping, num_env_runners=args.num_env_runners,
                                     num_envs_per_env_runner=args.num_envs_per_env_runner,
                                     train_batch_size=args.train_batch_size, minibatch_size=args.minibatch_size,
                                     num_epochs=args.num_epochs, lr=args.lr, seed=args.seed)
        import gymnasium

        import undulating_marl

        with open(os.path.join(args.out, "config.json"), "w") as f:
            json.dump({"args": vars(args), "env_settings": settings,
                       "versions": {"ray": ray.__version__, "gymnasium": gymnasium.__version__,
                                    "undulating_marl": undulating_marl.__version__},
                       "command": " ".join(sys.argv)}, f, indent=2)
        algo = um_rllib.build_algo(config, os.path.join(args.out, "ray_logs"))
        meta = {"mapping": args.mapping, "env_settings": settings}
        progress = open(os.path.join(args.out, "progress.csv"), "w")
        progress.write("iteration,env_steps,seconds,env_steps_per_s,agent_steps_per_s,mean_return\n")
        for it in range(1, args.iterations + 1):
            t0 = time.perf_counter()
            res = algo.train()
            dt = time.perf_counter() - t0
            runners = res.get("env_runners", {})
            steps = float(runners.get("num_env_steps_sampled", 0.0))
            agent_steps = sum(float(v) for v in runners.get("num_agent_steps_sampled", {}).values())
            ret = runners.get("episode_return_mean", float("nan"))
            progress.write(f"{it},{steps:.0f},{dt:.3f},{steps / dt:.1f},{agent_steps / dt:.1f},{ret}\n")
            progress.flush()
            print(f"iteration {it}: {steps:.0f} env steps in {dt:.1f} s ({agent_steps / dt:,.0f} agent-steps/s), "
                  f"mean return {ret}", flush=True)
            if it % args.checkpoint_every == 0 or it == args.iterations:
                path = algo.save(os.path.abspath(os.path.join(args.out, f"checkpoint_{it:05d}"))).checkpoint.path
                with open(os.path.join(path, "undulating_marl.json"), "w") as f:
                    json.dump(meta, f, indent=2)
                print(f"checkpoint: {path}", flush=True)
        progress.close()
        runners = um_rllib.runner_report(algo)
        with open(os.path.join(args.out, "runners.json"), "w") as f:
            json.dump(runners, f, indent=2)
        nodes = sorted({r["node_id"] for r in runners})
        print(f"env runners: {len(runners)} on {len(nodes)} node(s), "
              f"{sum(r['env_steps'] for r in runners)} env steps in all (runners.json)", flush=True)
        algo.stop()
    finally:
        ray.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
