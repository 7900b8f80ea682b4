"""Uplink channels (DESIGN 3.2): what a slot's semantic packet looks like at the server."""

from .ideal import IdealChannel, Reception

CHANNELS = {"ideal": IdealChannel}

__all__ = ["CHANNELS", "IdealChannel", "Reception", "make_channel"]


def make_channel(config: dict):
    """The channel named by ``config["name"]``, built from the rest of its config slice."""
    params = {k: v for k, v in config.items() if k != "name"}
    return CHANNELS[config["name"]](**params)
