"""The stable-baselines3 stack: env adapters, the residual policy, model files, callbacks and the run."""
