"""Adapters to other ecosystems (PettingZoo, Stable-Baselines3, Gymnasium, ONNX); each an extra."""
