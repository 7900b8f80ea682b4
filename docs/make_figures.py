"""Regenerate the pictures of docs/world.md and the README: python docs/make_figures.py"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from wmcdt_cli.methods import make_agent  # noqa: E402
from wmcdt_cli.world import UAVWorldEnv, WorldParams  # noqa: E402

OUT = Path(__file__).parent / "img"
SEED = 1_000_000  # the first evaluation episode of `wmcdt eval`


def main() -> None:
    env = UAVWorldEnv(render_mode="rgb_array")
    agent = make_agent({"name": "oracle"}, WorldParams())
    obs, info = env.reset(seed=SEED)
    big_start = env.first_person(128, 256)
    state, done, views = agent.reset(info, SEED), False, []
    while not done:
        state, action, _ = agent.act(state, obs, info)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        if len(views) < 1 and env._slot == 6:  # noqa: SLF001 - a mid-flight frame
            views.append((env.first_person(128, 256), obs["image"]))
    fig = plt.figure(figsize=(13, 5.2), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, width_ratios=[1, 1.5])
    top = fig.add_subplot(grid[:, 0])
    top.imshow(env.render())
    top.set_title(f"top-down map, oracle flight (seed {SEED})")
    panels = [(big_start, "first-person view at the start (128×256 render)"),
              (views[0][0], "after 6 slots, climbing (128×256 render)"),
              (views[0][1], "after 6 slots: the agent's 32×64 observation")]
    for row, (image, title) in enumerate(panels):
        ax = fig.add_subplot(grid[row, 1])
        ax.imshow(image, interpolation="nearest")
        ax.set_title(title, fontsize=9)
    for ax in fig.axes:
        ax.set_xticks([])
        ax.set_yticks([])
    OUT.mkdir(exist_ok=True)
    fig.savefig(OUT / "world.png", dpi=80)
    print(f"wrote {OUT / 'world.png'}")


if __name__ == "__main__":
    main()
