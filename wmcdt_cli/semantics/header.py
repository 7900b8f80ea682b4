"""The packet header: the UAV's own GPS/IMU state, quantised, in front of the image tokens.

Image tokens describe the image only; what the server cannot see in the image and cannot infer
from the commands it sent itself travels as a small fixed-length header (DESIGN 3.3): the goal's
bearing relative to the heading, the goal's distance and the altitude. Speeds and yaw rate are
left out: they follow the server's own (reliable-downlink) commands through the known lag.

Each field is a uniform quantiser of ``bits`` over its range; the server reads the bin centre,
so the error is at most half a step. Default widths, from the control error each step causes:

- bearing, 6 bits over [−π, π): ±2.8° — at the 70 m start distance a cross-track miss of 3.4 m
  if it were never corrected, inside the 5 m success radius; the error shrinks as the UAV closes.
- distance, 5 bits over [0, 160] m: ±2.5 m, half the success radius.
- altitude, 5 bits over [0, 40] m: ±0.63 m, below the 1 m vertical clearance the oracle keeps.

16 bits in all, two tokens' worth: at 96 bits/slot ten image tokens still fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# proprio indices (``world.env.PROPRIO_NAMES``): distance, sin β, cos β, altitude, ...
_DISTANCE, _SIN, _COS, _ALTITUDE = 0, 1, 2, 3


@dataclass(frozen=True)
class HeaderParams:
    """Field widths and ranges of the packet header; ``bearing_bits = 0`` etc. drops a field."""

    bearing_bits: int = 6
    distance_bits: int = 5
    distance_max_m: float = 160.0
    altitude_bits: int = 5
    altitude_max_m: float = 40.0

    def __post_init__(self):
        for name in ("bearing_bits", "distance_bits", "altitude_bits"):
            if not 0 <= getattr(self, name) <= 16:
                raise ValueError(f"tokens.header {name} must be in [0, 16]")
        if self.distance_max_m <= 0 or self.altitude_max_m <= 0:
            raise ValueError("tokens.header distance_max_m and altitude_max_m must be > 0")

    @property
    def bits(self) -> int:
        """ℓ of the header, counted in every packet that is sent."""
        return self.bearing_bits + self.distance_bits + self.altitude_bits


HEADERS = {"gps": HeaderParams(), "none": HeaderParams(0, 0, 160.0, 0, 40.0)}
FEATURES = 4  # dequantised (distance / max, sin β, cos β, altitude / max)


def header_params(name: str) -> HeaderParams:
    """The header named by ``tokens.header`` (``gps`` | ``none``); ValueError names the choices."""
    if name not in HEADERS:
        raise ValueError(f"tokens.header must be one of {sorted(HEADERS)}, got {name!r}")
    return HEADERS[name]


def _uniform(value: np.ndarray, low: float, high: float, bits: int) -> np.ndarray:
    """Bin centres of a ``bits``-bit uniform quantiser of [low, high] (values clipped)."""
    levels = 1 << bits
    step = (high - low) / levels
    index = np.clip(np.floor((np.asarray(value, np.float64) - low) / step), 0, levels - 1)
    return low + (index + 0.5) * step


def header_features(proprio: np.ndarray, p: HeaderParams) -> np.ndarray:
    """What the server reads from the header of a packet: (..., 7) proprio → (..., 4) float32
    (distance / max, sin β, cos β, altitude / max) at the bin centres; dropped fields are 0."""
    proprio = np.asarray(proprio, np.float64)
    out = np.zeros((*proprio.shape[:-1], FEATURES))
    if p.distance_bits:
        d = _uniform(proprio[..., _DISTANCE], 0.0, p.distance_max_m, p.distance_bits)
        out[..., 0] = d / p.distance_max_m
    if p.bearing_bits:
        bearing = np.arctan2(proprio[..., _SIN], proprio[..., _COS])
        b = _uniform(bearing, -math.pi, math.pi, p.bearing_bits)
        out[..., 1], out[..., 2] = np.sin(b), np.cos(b)
    if p.altitude_bits:
        z = _uniform(proprio[..., _ALTITUDE], 0.0, p.altitude_max_m, p.altitude_bits)
        out[..., 3] = z / p.altitude_max_m
    return out.astype(np.float32)


def header_embedding(features, dim: int):
    """The server's vector for a received header: (..., 4) features → (..., ``dim``) tensor.

    Fixed Fourier features (no parameters, so the agent and every learner agree): for each of
    the F = 4 fields x and octaves k = 0..dim/(2F) − 1, sin(2^k π x) and cos(2^k π x), scaled to
    the norm √dim of an encoder token. It sits at position N of the server's token set, where
    the set encoders read it like a token; its content is distinct from every image token's.
    """
    import torch

    octaves = dim // (2 * FEATURES)
    if octaves < 1 or dim % (2 * FEATURES):
        raise ValueError(f"header_embedding needs a multiple of {2 * FEATURES} dims, got {dim}")
    x = torch.as_tensor(features, dtype=torch.float32)
    freq = math.pi * 2.0 ** torch.arange(octaves, dtype=torch.float32)
    angle = (x.unsqueeze(-1) * freq).flatten(-2)  # (..., F·octaves)
    # sin² + cos² = 1 per pair: the norm is √(F·octaves) before the scale.
    return torch.cat([angle.sin(), angle.cos()], dim=-1) * math.sqrt(dim / (FEATURES * octaves))


def header_rows(proprio: np.ndarray, p: HeaderParams, dim: int):
    """What a learner rebuilds from replayed proprio: the server's header vectors (..., dim),
    ``header_embedding`` of ``header_features`` (so replay and acting agree)."""
    return header_embedding(header_features(proprio, p), dim)


def append_header(tokens, mask, features: np.ndarray, arrived: np.ndarray):
    """The server's set with the header as position N: (B, N, D) tokens and (B, N) mask, (B, 4)
    header features and (B,) arrival flags → (B, N + 1, D), (B, N + 1). A lost header is a
    zero, masked row, so what did not arrive is never read."""
    import torch

    flag = torch.as_tensor(np.asarray(arrived, np.float32))[:, None]
    row = header_embedding(np.asarray(features, np.float32), tokens.shape[-1]).to(tokens.dtype)
    return (torch.cat([tokens, (row * flag)[:, None]], dim=1),
            torch.cat([mask.float(), flag], dim=1))
