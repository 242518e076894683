# BenchMARL task config for undulating_marl's `gather_sparse` task (medium): gather with limited sensing: neighbours only within 15 m, each lost 20% of steps
# Loaded by undulating_marl.integrations.benchmarl_task (UndulatingMarlTask.GATHER_SPARSE.get_from_yaml(),
# or `python -m undulating_marl.integrations.benchmarl_task algorithm=mappo task=undulating_marl/gather_sparse`).
# The card: python -c "from undulating_marl.envs.tasks import card; print(card('gather_sparse'))"

# terrain split: train (procedural, for training), test (200 frozen fields), real (DEM crops)
split: train
# episode length in steps (also BenchMARL's evaluation rollout length); the task's own is 300
max_steps: 300
# any other EnvConfig setting on top of the task's, e.g. {n_robots: 6} or {action_type: discrete}
settings: {}
