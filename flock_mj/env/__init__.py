"""The environment layer: city generation, MJCF, physics, step kernels, reward, task and registry.

Nothing here imports from the layers above it (agent, baselines, adapters, evaluation, viz).
"""
