"""The exceptions railjax raises for bad input (each message a single line naming the culprit)."""


class ConfigError(ValueError):
    """An invalid run configuration (speed, length, step, rate, batch sizes, seeds...)."""


class ParameterError(ValueError):
    """A parameter value is invalid; the message names the parameter and its unit."""


class PresetError(ParameterError):
    """A preset that cannot be used; the message is ``preset NAME: reason`` on one line.

    Attributes:
        preset: the preset name or file as given.
        reason: why it was refused (the message without the ``preset NAME:`` prefix).
    """

    def __init__(self, preset, reason: str):
        self.preset = str(preset)
        self.reason = reason
        super().__init__(f"preset {self.preset}: {reason}")

    def __reduce__(self):  # pickles (multiprocessing) despite the two-argument constructor
        return type(self), (self.preset, self.reason)


class ResourceError(ConfigError):
    """A job whose estimated memory or work exceeds the limit (:mod:`railjax.common.resources`).

    The message is one line naming the estimate, the limit and what to change.
    """


class TrackError(ValueError):
    """An invalid track configuration or file; the message is one line and names the culprit."""
