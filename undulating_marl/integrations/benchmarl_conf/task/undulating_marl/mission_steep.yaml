# BenchMARL task config for undulating_marl's `mission_steep` task (hard): the mission with every robot an agent on steep fields, height patch observed
# Loaded by undulating_marl.integrations.benchmarl_task (UndulatingMarlTask.MISSION_STEEP.get_from_yaml(),
# or `python -m undulating_marl.integrations.benchmarl_task algorithm=mappo task=undulating_marl/mission_steep`).
# The card: python -c "from undulating_marl.envs.tasks import card; print(card('mission_steep'))"

# terrain split: train (procedural, for training), test (200 frozen fields), real (DEM crops)
split: train
# episode length in steps (also BenchMARL's evaluation rollout length); the task's own is 1500
max_steps: 1500
# any other EnvConfig setting on top of the task's, e.g. {n_robots: 6} or {action_type: discrete}
settings: {}
