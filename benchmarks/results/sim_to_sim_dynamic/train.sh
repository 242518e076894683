#!/bin/bash
# the reverse of sim_to_sim: gather cells trained on the dynamic robot, the protocol's arguments otherwise
cd "$(dirname "$0")/../../.."
for seed in 0 1; do
  out=benchmarks/results/sim_to_sim_dynamic/gather/ippo_seed$seed
  if grep -q '"stopped": "completed"' $out/timing.json 2>/dev/null; then continue; fi
  extra=""; [ -f $out/checkpoint.pt ] && extra="--resume"
  .venv/bin/python baselines/train_fast.py --task gather --algo ippo --num-envs 256 --steps 32 --robot-steps 30965760 \
    --epochs 4 --minibatch 2048 --lr 0.0003 --gamma 0.98 --lmbda 0.95 --clip 0.2 --entropy 0.0001 \
    --eval-every 1548288 --eval-episodes 40 --seed $seed --env '{"robot": {"motion": "dynamic"}}' --out $out $extra
done
