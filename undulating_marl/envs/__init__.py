"""The environments over the core: the PettingZoo ParallelEnv, the batched vector env, the SB3 VecEnv, the Gymnasium env, reward wrappers, named tasks and rendering."""
