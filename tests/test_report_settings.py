"""`wmcdt report` never pools different experiments: rows are keyed by every setting that
differs between the logs read, shown as columns, and named in one line (issue 21)."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest
from omegaconf import OmegaConf
from rich.console import Console

from wmcdt_cli.analysis import write_report
from wmcdt_cli.analysis.comparisons import claims_table, claims_text
from wmcdt_cli.analysis.settings import differing_settings, flatten
from wmcdt_cli.launch import compose_checked
from wmcdt_cli.runlog import McapSink


def config(*overrides: str) -> dict:
    """The resolved config `wmcdt eval` would store for these overrides."""
    (cfg,) = compose_checked("eval", ["method=random", *overrides])
    return OmegaConf.to_container(cfg, resolve=True)


def write_log(path: Path, cfg: dict, seed: int, method: str = "random",
              selector: str = "none", returns=(1.0, 0.5)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with McapSink(path, {"config": {"yaml": OmegaConf.to_yaml(cfg)}}) as sink:
        for i, ret in enumerate(returns):
            sink.write("/step", {"episode": i, "t": 0})
            sink.write("/episode", {
                "episode": i, "mode": "eval", "method": method, "selector": selector,
                "budget": int(cfg["budget"]), "seed": seed, "env_seed": 1_000_000 + i,
                "env_steps": 10, "length": 10, "return": ret, "discounted_return": ret,
                "bits": 1000, "discounted_bits": 1000.0, "gamma": 0.99, "success": ret > 0.7,
                "collision": False, "truncated": False})
    return path


@pytest.mark.parametrize(("first", "second", "setting", "values"), [
    (["world=default"], ["world=easy"], "world.name", {"default", "easy"}),
    (["channel=fixed_per", "channel.per=0.1"], ["channel=fixed_per", "channel.per=0.2"],
     "channel.per", {"0.1", "0.2"}),
    (["experiment_name=default"], ["experiment_name=per10"], "experiment_name",
     {"default", "per10"}),
])
def test_two_configurations_give_two_rows_with_the_setting_shown(tmp_path, first, second,
                                                                  setting, values):
    write_log(tmp_path / "runs/a/eval-budget=96.mcap", config(*first), seed=0)
    write_log(tmp_path / "runs/b/eval-budget=96.mcap", config(*second), seed=0)
    console = Console(record=True, width=160)
    result = write_report([tmp_path / "runs"], tmp_path / "out", console)
    assert result.summary.height == 2
    assert set(result.summary[setting].to_list()) == values
    assert result.summary["seeds"].to_list() == [1, 1]  # same seed 0 twice, never "2 seeds"
    text = console.export_text()
    assert f"Settings that differ between the logs read, so rows are split by them and show " \
           f"them as columns: {setting}." in text
    md = (tmp_path / "out/report.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| method"))
    assert f"| mode | {setting} | episodes |" in header
    assert setting in pl.read_csv(tmp_path / "out/report.csv").columns
    assert f"full tables in {tmp_path / 'out'}/: report.md, report.csv, report.tex" in text


def test_seeds_and_bookkeeping_do_not_split_rows(tmp_path):
    write_log(tmp_path / "runs/s0/eval-budget=96.mcap", config("seed=0"), seed=0)
    write_log(tmp_path / "runs/s1/eval-budget=96.mcap",
              config("seed=1", "eval.episodes=50", "train.env_steps=5", "progress=false",
                     f"runs_root={tmp_path}"), seed=1)
    result = write_report([tmp_path / "runs"], tmp_path / "out", Console(width=160))
    assert result.summary.height == 1 and result.summary["seeds"].item() == 2
    assert result.summary.columns[:5] == ["method", "selector", "budget", "mode", "episodes"]


def test_group_keys_are_compared_within_the_same_option():
    fading, per10 = config(), config("channel=fixed_per", "channel.per=0.1")
    # the fading channel's parameters are absent from fixed_per: only the name differs
    assert differing_settings([fading, per10]) == ["channel.name"]
    assert differing_settings([per10, config("channel=fixed_per", "channel.per=0.3")]) == [
        "channel.per"]
    # two methods' own hyper-parameters are not settings (the method column tells them apart)
    assert differing_settings([config(), config("method=bc")]) == []
    assert differing_settings([config("eval.selector=random"), config()]) == ["eval.selector"]
    planned = config("method=wmcdt", "eval.plan.samples=256")  # a planned eval: its own row
    assert differing_settings([planned, config("method=wmcdt")]) == ["eval.plan.samples"]
    assert flatten({"a": {"b": [1, 2], "c": None, "d": "x"}}) == {
        "a.b": "[1, 2]", "a.c": "null", "a.d": "x"}


def test_claims_compare_like_with_like_and_show_no_interval_for_one_seed(tmp_path):
    runs = tmp_path / "runs"
    for method, selector, ret in (("wmcdt", "civ", (1.0, 0.9)), ("ppo", "policy", (0.5, 0.4))):
        for channel in ("ideal", "uav_fading"):
            write_log(runs / f"{method}-{channel}/eval-budget=96.mcap",
                      config(f"channel={channel}"), seed=0, method=method, selector=selector,
                      returns=ret)
    result = write_report([runs], tmp_path / "out", Console(width=200))
    assert result.summary.height == 4 and "channel.name" in result.summary.columns
    from wmcdt_cli.analysis.report import final_evaluations
    from wmcdt_cli.analysis.settings import settings_frame

    frame, names = settings_frame({path: cfg for path, cfg in _configs(runs).items()})
    final = final_evaluations(_episodes(runs).join(frame, on="file"))
    claims = claims_table(final, reps=200, settings=names)
    assert claims.height == 2 and set(claims["channel.name"].to_list()) == {"ideal",
                                                                            "uav_fading"}
    text = claims_text(claims)
    assert "channel.name" in text.headers
    ppo_rows = [row for row in text.rows if row[0] == "ppo"]
    assert all("[" not in cell for row in ppo_rows for cell in row[4:])  # 1 seed: no interval
    assert "single seed" in text.note


def _configs(runs: Path) -> dict:
    from wmcdt_cli.analysis import find_logs, load_logs

    return load_logs(find_logs([runs])).configs


def _episodes(runs: Path) -> pl.DataFrame:
    from wmcdt_cli.analysis import find_logs, load_logs

    return load_logs(find_logs([runs])).episodes


@pytest.mark.parametrize("width", [80, 120])
def test_the_terminal_table_fits_and_keeps_return_per_kbit(tmp_path, width):
    write_log(tmp_path / "runs/a/eval-budget=96.mcap", config("world=easy"), seed=0)
    for seed in (1, 2):
        write_log(tmp_path / f"runs/s{seed}/eval-budget=96.mcap", config(), seed=seed,
                  returns=(0.3 * seed, 1.5))
    console = Console(record=True, width=width)
    write_report([tmp_path / "runs"], tmp_path / "out", console)
    text = console.export_text()
    table = text[:text.index("Per seed")]
    assert "wmcdt report" in table and "return /" in table and "kbit" in table
    assert "config" in table and "A: world.name=default" in text  # settings as a legend
    assert all(len(line.rstrip()) <= width for line in table.splitlines())
