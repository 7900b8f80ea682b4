"""How the evaluation episodes of a controller fail, beside the floor's and the ceiling's.

    python benchmarks/failure_modes.py LABEL=runs/E/wmcdt-civ/budget=96/seed=0/eval-budget=96.mcap \
        [LABEL=...] [--out FILE.json]

Each log is one ``wmcdt eval`` (or ``train.final_eval``) log; its world's limits (the ceiling
``z_max_m``, the UAV's radius and speed limits) come from the ``config.yaml`` beside it. Every
collision is classified by what it struck (``analysis.failures``: the border, an obstacle taller
than the ceiling that only a turn avoids, or a climbable one) with the medians of the slot, the
altitude, the obstacle's height above the UAV, the distance left to the goal and the last
commanded speeds; the flight profile over all slots sets the controller's speeds beside the
oracle's. Logs that played the same episodes (the same ``eval.seed_base``) compare episode by
episode. Reads logs only.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ladder_table import eval_log  # the same refusal of a truncated or episode-less log
from omegaconf import OmegaConf

from wmcdt_cli.analysis.failures import collision_rows, failure_summary, flight_profile

LIMITS = ("uav_radius_m", "z_max_m", "max_forward_mps", "max_vertical_mps")
COLUMNS = [("success", "success", "%"), ("collisions", "collisions", "n"),
           ("tall", "tall (turn only)", "n"), ("climbable", "climbable", "n"),
           ("border", "border", "n"), ("median_slot", "slot", "f0"),
           ("median_z_m", "z (m)", "f1"), ("median_obstacle_above_m", "obstacle above (m)", "f1"),
           ("median_goal_distance_m", "goal left (m)", "f1"),
           ("median_forward", "v_f at crash", "%"), ("median_vertical", "v_z at crash", "%"),
           ("full_speed", "slots at full v_f", "%"), ("near_stop", "slots at v_f ≤ 10 %", "%")]


def world_limits(log: Path) -> dict[str, float]:
    config = log.parent / "config.yaml"
    if not config.exists():
        raise SystemExit(f"{log}: no config.yaml beside it; pass a log inside its run directory")
    world = OmegaConf.load(config).world
    return {key: float(world[key]) for key in LIMITS}


def reduce_log(log: Path) -> dict:
    records, episodes = eval_log(log, ("/scene", "/step"))
    if len(records["/scene"]) != len(episodes):
        raise SystemExit(f"{log}: {len(records['/scene'])} scenes for {len(episodes)} "
                         "episodes; the log must hold one /scene per episode")
    limits = world_limits(log)
    rows = collision_rows(records["/scene"], records["/step"], episodes, limits)
    summary = failure_summary(rows, len(episodes))
    summary["success"] = sum(bool(e["success"]) for e in episodes) / len(episodes)
    summary.update(flight_profile(records["/step"], limits["max_forward_mps"],
                                  limits["max_vertical_mps"]))
    return {"summary": summary, "collisions": rows}


def _cell(value: float, kind: str) -> str:
    if value != value:  # NaN: no collision had this figure
        return "–"
    if kind == "%":
        return f"{100 * value:.0f} %"
    return f"{value:.{kind[1:]}f}" if kind.startswith("f") else f"{int(value)}"


def markdown(results: dict[str, dict]) -> str:
    head = "| controller | " + " | ".join(title for _, title, _ in COLUMNS) + " |"
    rule = "|---|" + "---:|" * len(COLUMNS)
    lines = [head, rule]
    for label, result in results.items():
        cells = [_cell(result["summary"][key], kind) for key, _, kind in COLUMNS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="+", help="LABEL=path/to/eval-budget=U.mcap")
    parser.add_argument("--out", type=Path, help="also write the summaries and rows as JSON")
    args = parser.parse_args(argv)
    results = {}
    for item in args.logs:
        label, sep, path = item.partition("=")
        if not sep or not path or "/" in label:  # a bare path holds '=' in budget=U
            raise SystemExit(f"{item!r}: give each log as LABEL=PATH")
        log = Path(path)
        if not log.exists():
            raise SystemExit(f"{log}: no such log")
        results[label] = reduce_log(log)
    print(markdown(results))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
