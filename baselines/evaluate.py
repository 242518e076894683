"""Compare policies on a fixed, named seed set: the main job.

    python baselines/evaluate.py                      # quick: 10 seeds, the default task (paper_gather)
    python baselines/evaluate.py --full               # the full 100-seed set
    python baselines/evaluate.py --model runs/ppo/final_model.zip --task paper_gather

Also ``undulating-marl evaluate ...`` and ``make demo``. Policies: random, the paper's
controller with and without tilt stabilisation, the improved ``lookahead`` variant,
the shipped PPO model and any SB3 model given. Writes results.md/json, episodes.csv,
marl_eval.json, measures.png/.pdf, traces.png/.pdf and one GIF per policy (cropped to
the team) to ``--out``. The logic lives in :mod:`undulating_marl.tools.evaluation`.
"""

from undulating_marl.tools.evaluation import main

if __name__ == "__main__":
    raise SystemExit(main())
