"""Video frames of a replayed episode, side by side, and their encoding (MP4 or GIF).

Left: the top-down map (obstacles by height, trajectory so far, UAV, goal) with the base
station. Right: the UAV's first-person frame, with the token grid of the slot (the logged
encoder's, 4 × 8 by default) drawn over it (dimmed: not selected; green: received; red: lost),
and the slot's numbers. Bottom: SNR,
PER, bits per slot and reward over the whole episode, with a cursor at the current slot.
The strip is drawn once with matplotlib (Agg); each frame is then composed with Pillow.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .errors import UserError

MAP_PX = 400
FP_WIDTH_PX = 320  # the first-person frame is enlarged by a whole factor to at most this
WIDTH, STRIP_PX = 736, 256  # multiples of 16, so that H.264 needs no resize
HEIGHT = MAP_PX + STRIP_PX
RECEIVED, LOST, BASE = (40, 200, 70), (230, 40, 40), (230, 160, 20)
STRIP_SERIES = (("snr_db", "SNR (dB)"), ("per", "PER"), ("bits", "bits/slot"),
                ("reward", "reward"))


@cache
def _font(size: int) -> ImageFont.FreeTypeFont:
    # matplotlib ships DejaVu Sans, which has the "·" and "—" that Pillow's bitmap font lacks
    from matplotlib import font_manager

    return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), size)


class Strip:
    """The time-series strip of one episode, with the pixel column of each slot."""

    def __init__(self, steps: list[dict[str, Any]], slot_s: float):
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib import pyplot as plt

        t = np.arange(len(steps)) * slot_s
        fig, axes = plt.subplots(len(STRIP_SERIES), 1, sharex=True, dpi=100,
                                 figsize=(WIDTH / 100, STRIP_PX / 100))
        for ax, (key, label) in zip(axes, STRIP_SERIES, strict=True):
            values = np.array([np.nan if s[key] is None else s[key] for s in steps], float)
            ax.plot(t, values, lw=1.0, color="#1e6edc", drawstyle="steps-post")
            ax.set_ylabel(label, fontsize=7, rotation=0, ha="right", va="center")
            ax.tick_params(labelsize=6, length=2, pad=1)
            ax.grid(alpha=0.3, lw=0.5)
        axes[-1].set_xlabel("simulated time (s)", fontsize=7, labelpad=1)
        axes[-1].set_xlim(0, max(t[-1], slot_s))
        fig.subplots_adjust(left=0.11, right=0.99, top=0.98, bottom=0.15, hspace=0.15)
        fig.canvas.draw()
        self.image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        self.columns = [int(axes[0].transData.transform((x, 0))[0]) for x in t]
        self.rows = (int(STRIP_PX - axes[0].bbox.y1), int(STRIP_PX - axes[-1].bbox.y0))
        plt.close(fig)

    def at(self, t: int) -> Image.Image:
        image = Image.fromarray(self.image)
        column = self.columns[min(t, len(self.columns) - 1)]
        ImageDraw.Draw(image).line([(column, self.rows[0]), (column, self.rows[1])],
                                   fill=LOST, width=1)
        return image


def map_xy(area_m: float, x: float, y: float) -> tuple[float, float]:
    """World metres → top-down map pixels (row 0 at the northern edge)."""
    scale = MAP_PX / area_m
    return x * scale, MAP_PX - y * scale


def compose_frame(frame, strip: Strip, area_m: float, base_station, status: str,
                  grid: tuple[int, int] = (4, 8)) -> np.ndarray:
    """One RGB frame (HEIGHT × WIDTH) of ``frame`` (a ``replay.Frame``); ``grid``: the (rows,
    cols) token grid drawn over the first-person view."""
    canvas = Image.new("RGB", (WIDTH, HEIGHT), (255, 255, 255))
    top = Image.fromarray(frame.top_down)
    draw_map = ImageDraw.Draw(top)
    if base_station is not None:
        bx, by = map_xy(area_m, base_station[0], base_station[1])
        draw_map.regular_polygon((min(max(bx, 9), MAP_PX - 9), min(max(by, 9), MAP_PX - 9), 9),
                                 3, fill=BASE, outline=(0, 0, 0))
    canvas.paste(top, (0, 0))
    view = _token_view(frame.first_person, frame.step, grid)
    canvas.paste(view, (WIDTH - view.width - 8, 8))
    ImageDraw.Draw(canvas).multiline_text((MAP_PX + 10, 185), _caption(frame, status),
                                          fill=(20, 20, 20), spacing=6, font=_font(12))
    canvas.paste(strip.at(frame.t), (0, MAP_PX))
    return np.asarray(canvas)


def _token_view(image: np.ndarray, step: dict[str, Any] | None,
                grid: tuple[int, int] = (4, 8)) -> Image.Image:
    """The first-person frame, enlarged, with the slot's ``grid`` of tokens drawn over it."""
    scale = max(1, FP_WIDTH_PX // image.shape[1])
    height, width = image.shape[0] * scale, image.shape[1] * scale
    view = Image.fromarray(image).resize((width, height), Image.Resampling.NEAREST).convert("RGBA")
    if step is None:
        return view.convert("RGB")
    overlay = Image.new("RGBA", view.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(overlay)
    rows, cols = grid
    cell_h, cell_w = height // rows, width // cols
    for n in range(rows * cols):
        row, col = divmod(n, cols)  # token n covers grid cell divmod(n, cols), row 0 on top
        box = (col * cell_w, row * cell_h, (col + 1) * cell_w - 1, (row + 1) * cell_h - 1)
        if step["lost"][n]:
            draw.rectangle(box, fill=(*LOST, 70), outline=(*LOST, 255), width=2)
        elif step["received"][n]:
            draw.rectangle(box, outline=(*RECEIVED, 255), width=2)
        elif not step["mask"][n]:
            draw.rectangle(box, fill=(0, 0, 0, 110))
    return Image.alpha_composite(view, overlay).convert("RGB")


def _caption(frame, status: str) -> str:
    step = frame.step
    lines = [*status.split("\n"), f"slot {frame.t}"]
    if step is None:
        return "\n".join([*lines, "final state"])
    sent, lost = int(np.sum(step["mask"])), int(np.sum(step["lost"]))
    snr = "—" if step["snr_db"] is None else f"{step['snr_db']:.1f} dB"
    per = "—" if step["per"] is None else f"{step['per']:.3f}"
    los = {True: "LoS", False: "NLoS", None: "—"}[step["los"]]
    return "\n".join([*lines,
                      f"tokens sent {sent}, lost {lost}, bits {step['bits']}",
                      f"SNR {snr} ({los}), PER {per}",
                      f"reward {step['reward']:.2f}, distance {step['distance']:.1f} m",
                      "grid: dim = not sent, green = received,", "red = lost",
                      "map: ▲ base station, ○ goal"])


def encode(path: Path, frames: Iterable[np.ndarray], fps: float,
           on_frame: Callable[[], None] = lambda: None) -> int:
    """Write ``frames`` to ``path`` (.mp4 with imageio's ffmpeg plugin, .gif with Pillow);
    returns the number of frames. The file is written beside and renamed at the end."""
    # the suffix stays last: ffmpeg picks the container by it
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")
    count = 0
    try:
        if path.suffix == ".gif":
            images = []
            for frame in frames:
                images.append(Image.fromarray(frame).quantize(colors=128, dither=Image.Dither.NONE))
                on_frame()
            images[0].save(partial, format="GIF", save_all=True, append_images=images[1:],
                           duration=round(1000 / fps), loop=0, optimize=True)
            count = len(images)
        else:
            with _mp4_writer(partial, fps) as writer:
                for frame in frames:
                    writer.append_data(frame)
                    count += 1
                    on_frame()
        partial.replace(path)
    finally:
        partial.unlink(missing_ok=True)
    return count


def _mp4_writer(path: Path, fps: float):
    try:
        import imageio.v2 as imageio
    except ModuleNotFoundError as exc:
        raise UserError("MP4 output needs imageio with its ffmpeg plugin: pip install "
                        "'imageio[ffmpeg]', or pass --out FILE.gif") from exc
    return imageio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264", quality=7,
                              pixelformat="yuv420p", macro_block_size=16)
