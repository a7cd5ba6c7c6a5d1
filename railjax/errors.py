"""The exceptions railjax raises for bad input (each message a single line naming the culprit)."""


class ConfigError(ValueError):
    """An invalid run configuration (speed, length, step, rate, batch sizes...)."""
