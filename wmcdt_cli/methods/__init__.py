"""Methods (DESIGN 3.7): one agent protocol, one registry."""

from .base import Agent, RandomAgent
from .oracle import OracleAgent

METHODS = {"oracle": OracleAgent, "random": RandomAgent}

__all__ = ["METHODS", "Agent", "OracleAgent", "RandomAgent", "make_agent"]


def make_agent(config: dict, world):
    """The agent named by ``config["name"]``, built from its config slice and the world params."""
    params = {k: v for k, v in config.items() if k != "name"}
    return METHODS[config["name"]](world=world, **params)
