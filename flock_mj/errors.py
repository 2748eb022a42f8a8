"""Exceptions raised by flock_mj; every one is a ValueError subclass that names the bad value."""


class FlockError(ValueError):
    """Base class for flock_mj input errors."""


class ConfigError(FlockError):
    """An unknown config key or a value outside its allowed range."""


class ActionError(FlockError):
    """An action that is mis-shaped, NaN or infinite."""


class WorldError(FlockError):
    """A world that cannot be built (start, target or buildings cannot be placed)."""


class CheckpointError(FlockError):
    """A checkpoint that is missing, truncated, mismatched or not a checkpoint."""
