"""The error a node raises for an invalid configuration (shared by the node modules)."""


class ConfigError(Exception):
    """A node's configuration is invalid; main() prints it on one line and exits non-zero."""
