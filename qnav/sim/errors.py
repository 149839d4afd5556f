"""The simulator's one error type, apart so that the layout and map modules can raise it without importing the
config (which imports them)."""


class ConfigError(ValueError):
    """A setting that cannot describe a world; the message names the field."""
