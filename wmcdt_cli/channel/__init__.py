"""Uplink channels (DESIGN 3.2): what a slot's semantic packet looks like at the server."""

from .base import Channel
from .fixed_per import FixedPerChannel
from .ideal import IdealChannel
from .tokens import LOSS_MODES, Reception
from .uav_fading import UavFadingChannel, UavFadingParams

CHANNELS = {"uav_fading": UavFadingChannel, "fixed_per": FixedPerChannel, "ideal": IdealChannel}

__all__ = ["CHANNELS", "LOSS_MODES", "Channel", "FixedPerChannel", "IdealChannel", "Reception",
           "UavFadingChannel", "UavFadingParams", "make_channel"]


def make_channel(config: dict, world=None):
    """The channel named by ``config["name"]``, built from the rest of its config slice.

    ``world`` (a ``WorldParams``) lets a geometric channel check its placement at config time.
    """
    params = {k: v for k, v in config.items() if k != "name"}
    cls = CHANNELS[config["name"]]
    return cls(world=world, **params) if getattr(cls, "needs_world", False) else cls(**params)
