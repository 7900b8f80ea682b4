"""The vision-ladder table of docs/results.md, from the ladders of several seeds.

    python benchmarks/ladder_table.py docs/ladders/wmcdt_te4_100k_seed{0,1,2}.json \
        [--eval runs/te4_100k/wmcdt-civ/budget=96/seed={0,1,2}/eval-budget=96.mcap] \
        [--metric success] [--level 0.95] [--out FILE.md]

Reads only the JSON files ``benchmarks/vision_ladder.py --out`` writes and, with ``--eval``,
the ``/episode`` records of each seed's ``wmcdt eval`` log (in the same order as the ladders):
the budgeted column, the controller's own gate over the run's channel. One row per seed, then
the mean with Student's t interval over the seeds (``analysis.t_interval``), then the floor
(``goal_seeker``) and the ceiling (``oracle``) on the same episodes. A floor or ceiling that
differs between the files means they did not play the same episodes: that is an error.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from wmcdt_cli.analysis import t_interval
from wmcdt_cli.runlog import read_topics

REFERENCES = ("goal_seeker", "oracle")
PERCENT = {"success", "collision"}


def eval_log(log: Path, topics: tuple[str, ...] = ()) -> tuple[dict, list[dict]]:
    """(records of ``topics``, the evaluation episodes) of one complete ``eval-budget=<U>.mcap``;
    a truncated log or one without evaluation episodes is named and refused."""
    read = read_topics(log, ["/episode", *topics])
    episodes = [e for e in read.records["/episode"] if e.get("mode", "eval") == "eval"]
    if not read.complete or not episodes:
        raise SystemExit(f"{log}: {read.problem or 'no evaluation episodes'}; pass the log "
                         "that `wmcdt eval` (or train.final_eval) wrote")
    return read.records, episodes


def budgeted(log: Path, metric: str) -> float:
    """The mean of ``metric`` over the evaluation episodes of one ``eval-budget=<U>.mcap``."""
    _, episodes = eval_log(log)
    return sum(float(e[metric]) for e in episodes) / len(episodes)


def _cell(value: float, metric: str, half: float | None = None) -> str:
    scale, unit = (100.0, " %") if metric in PERCENT else (1.0, "")
    text = f"{scale * value:.1f}"
    if half is not None:
        text += f" ± {scale * half:.1f}"
    return text + unit


def ladder_rows(ladders: dict[str, dict], budget: dict[str, float] | None, metric: str,
                level: float) -> list[list[str]]:
    """Table rows: a header, one row per seed, the mean ± t half-width, the floor, the ceiling."""
    first = next(iter(ladders.values()))
    rungs = [k for k in first if k not in REFERENCES]
    for name, ladder in ladders.items():
        if [k for k in ladder if k not in REFERENCES] != rungs:
            raise SystemExit(f"{name}: its token counts differ from the first file's; run "
                             "vision_ladder.py with the same --tokens for every seed")
    columns = rungs + (["budgeted"] if budget else [])
    rows = [["controller", *columns]]
    values = {c: [] for c in columns}
    for name, ladder in ladders.items():
        row = {k: ladder[k][metric] for k in rungs}
        if budget:
            row["budgeted"] = budget[name]
        for c in columns:
            values[c].append(row[c])
        rows.append([name, *(_cell(row[c], metric) for c in columns)])
    summary = [t_interval(values[c], level) for c in columns]
    rows.append([f"mean ± {level:.0%} t interval ({len(ladders)} seeds)",
                 *(_cell(m, metric, h) for m, h in summary)])
    for ref in REFERENCES:
        seen = {round(ladder[ref][metric], 9) for ladder in ladders.values() if ref in ladder}
        if len(seen) > 1:
            raise SystemExit(f"the {ref} rows differ between the files ({sorted(seen)}): the "
                             "ladders did not play the same evaluation episodes")
        if seen:
            rows.append([f"`{ref}`", _cell(seen.pop(), metric), *[""] * (len(columns) - 1)])
    return rows


def markdown(rows: list[list[str]]) -> str:
    head, *body = rows
    lines = ["| " + " | ".join(head) + " |", "|---" + "|---:" * (len(head) - 1) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in body]) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ladders", nargs="+", type=Path)
    parser.add_argument("--eval", nargs="*", type=Path, default=None)
    parser.add_argument("--metric", default="success",
                        choices=["success", "collision", "discounted_return"])
    parser.add_argument("--level", type=float, default=0.95)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.eval and len(args.eval) != len(args.ladders):
        raise SystemExit(f"--eval has {len(args.eval)} logs for {len(args.ladders)} ladders; "
                         "give one per ladder, in the same order")
    ladders = {}
    for path in args.ladders:
        if not path.is_file():
            raise SystemExit(f"{path} does not exist; write it with vision_ladder.py --out")
        ladders[path.stem] = json.loads(path.read_text())
    budget = {path.stem: budgeted(log, args.metric)
              for path, log in zip(args.ladders, args.eval, strict=True)} if args.eval else None
    text = markdown(ladder_rows(ladders, budget, args.metric, args.level))
    sys.stdout.write(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
