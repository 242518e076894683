"""Integrations with RL libraries that need extras: Ray RLlib and TorchRL."""
