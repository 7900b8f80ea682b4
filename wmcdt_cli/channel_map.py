"""`wmcdt channel-map`: heatmaps of the uplink's median SNR and mean PER over one layout."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf

from .channel.maps import LinkMap, link_map
from .channel.uav_fading import UavFadingChannel
from .errors import UserError
from .runs import check_writable
from .world import UAVWorldEnv, world_params_from_dict


def build(cfg: DictConfig):
    """(world params, channel) of ``cfg``, checked; raises UserError."""
    if cfg.channel.name != "uav_fading":
        raise UserError(f"channel-map draws the fading uplink; got channel={cfg.channel.name}, "
                        "use channel=uav_fading")
    checks = [(cfg.grid_m > 0, "grid_m must be > 0"), (cfg.samples >= 1, "samples must be >= 1"),
              (cfg.payload_bits >= 1, "payload_bits must be >= 1"),
              (len(cfg.altitudes_m) >= 1 and min(cfg.altitudes_m) > 0,
               "altitudes_m must be a non-empty list of heights > 0")]
    for ok, message in checks:
        if not ok:
            raise UserError(message)
    try:
        world = world_params_from_dict(OmegaConf.to_container(cfg.world, resolve=True))
        params = {k: v for k, v in OmegaConf.to_container(cfg.channel, resolve=True).items()
                  if k != "name"}
        channel = UavFadingChannel(world=world, **params)
    except (ValueError, TypeError) as exc:
        raise UserError(f"invalid configuration: {exc}") from exc
    check_writable(Path(cfg.out_dir))
    return world, channel


def make_map(cfg: DictConfig, out_dir: Path) -> tuple[LinkMap, list[Path]]:
    """Compute the map of ``cfg`` and write ``channel-map.png`` and ``channel-map.csv``."""
    world, channel = build(cfg)
    env = UAVWorldEnv(world, observe_image=False)
    env.reset(seed=int(cfg.seed))
    rng = np.random.default_rng([int(cfg.seed), 0xC4A7])
    result = link_map(channel.params, env.layout, list(cfg.altitudes_m), float(cfg.grid_m),
                      int(cfg.payload_bits), int(cfg.samples), rng)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [_write_csv(result, out_dir / "channel-map.csv"),
               _write_png(result, channel, env, out_dir / "channel-map.png")]
    return result, written


def summary_rows(result: LinkMap) -> list[tuple[str, ...]]:
    """Per altitude: LoS share, median SNR, mean PER and the share of the area at PER ≥ 20 %."""
    rows = []
    for i, z in enumerate(result.altitudes_m):
        free = np.isfinite(result.snr_db[i])
        rows.append((f"{z:g}", f"{100 * np.nanmean(result.los[i]):.0f} %",
                     f"{np.median(result.snr_db[i][free]):.1f}",
                     f"{100 * np.nanmean(result.per[i]):.1f} %",
                     f"{100 * np.mean(result.per[i][free] >= 0.2):.0f} %"))
    return rows


def _write_csv(result: LinkMap, path: Path) -> Path:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["x_m", "y_m", "z_m", "los", "median_snr_db", "mean_per"])
        for a, z in enumerate(result.altitudes_m):
            for r, y in enumerate(result.y_m):
                for c, x in enumerate(result.x_m):
                    if np.isfinite(result.snr_db[a, r, c]):
                        writer.writerow([x, y, z, int(result.los[a, r, c]),
                                         f"{result.snr_db[a, r, c]:.3f}",
                                         f"{result.per[a, r, c]:.5f}"])
    os.replace(tmp, path)
    return path


def _write_png(result: LinkMap, channel, env, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(result.altitudes_m)
    fig, axes = plt.subplots(n, 2, figsize=(9, 4 * n), squeeze=False, constrained_layout=True)
    extent = (0, env.layout.area_size_m, 0, env.layout.area_size_m)
    bs = channel.params.bs_xy_m
    for i, z in enumerate(result.altitudes_m):
        for ax, data, title, kw in [
            (axes[i, 0], result.snr_db[i], f"median SNR (dB), z = {z:g} m",
             {"cmap": "viridis", "vmin": -10, "vmax": 50}),
            (axes[i, 1], result.per[i], f"mean PER, z = {z:g} m",
             {"cmap": "magma_r", "vmin": 0, "vmax": 1}),
        ]:
            image = ax.imshow(data, origin="lower", extent=extent, **kw)
            ax.plot(*bs, marker="^", color="red", markersize=9, clip_on=False)
            ax.set_title(title, fontsize=10)
            fig.colorbar(image, ax=ax, shrink=0.8)
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=70)
    plt.close(fig)
    os.replace(tmp, path)
    return path
