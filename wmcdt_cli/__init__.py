"""wmcdt: world-model causal digital twins for semantic communication in physical AI."""

from importlib.metadata import PackageNotFoundError, version

from .world import register as _register_envs

try:
    __version__ = version("wmcdt")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

_register_envs()
