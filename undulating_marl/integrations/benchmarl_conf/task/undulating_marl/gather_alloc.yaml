# BenchMARL task config for undulating_marl's `gather_alloc` task (medium): gather with no slot allocated by the env: each follower sees every slot and the team's formation reward, and the nine must share the slots out themselves
# Loaded by undulating_marl.integrations.benchmarl_task (UndulatingMarlTask.GATHER_ALLOC.get_from_yaml(),
# or `python -m undulating_marl.integrations.benchmarl_task algorithm=mappo task=undulating_marl/gather_alloc`).
# The card: python -c "from undulating_marl.envs.tasks import card; print(card('gather_alloc'))"

# terrain split: train (procedural, for training), test (200 frozen fields), real (DEM crops)
split: train
# episode length in steps (also BenchMARL's evaluation rollout length); the task's own is 300
max_steps: 300
# any other EnvConfig setting on top of the task's, e.g. {n_robots: 6} or {action_type: discrete}
settings: {}
