"""Figures (and their points as tables) over swept settings, read from each log's stored config
(MCAP metadata):
return per kbit against the packet error rate (paper Fig. per), and WM-CDT's ablations
against the imagination horizon (Figs. dynamics, encoder, selection)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import polars as pl

from wmcdt_cli.analysis.comparisons import OWN_SELECTOR, per_seed
from wmcdt_cli.analysis.plots import pyplot, save
from wmcdt_cli.analysis.render import FORMATS, TextTable, write_table

# column → path in the resolved config
SETTINGS = {"channel": ("channel", "name"), "per": ("channel", "per"),
            "twin_variant": ("twin", "variant"), "encoder_variant": ("encoder", "variant"),
            "horizon": ("method", "horizon")}
# ablation figure → the setting whose values are its lines
ABLATIONS = {"dynamics": "twin_variant", "encoder": "encoder_variant", "selection": "selector"}
DEFAULTS = {"twin_variant": "rssm", "encoder_variant": "td", "selector": "civ"}


def _lookup(config: dict, path: tuple[str, ...]):
    for key in path:
        if not isinstance(config, dict) or key not in config:
            return None
        config = config[key]
    return config


def run_settings(configs: dict[Path, dict]) -> pl.DataFrame:
    """One row per file: its path and the swept settings of the config it was logged with."""
    rows = []
    for file, config in configs.items():
        row = {name: _lookup(config or {}, path) for name, path in SETTINGS.items()}
        rows.append({"file": str(file), **{k: None if v is None else str(v)
                                           for k, v in row.items()}})
    schema = {"file": pl.String, **{name: pl.String for name in SETTINGS}}
    return pl.DataFrame(rows, schema=schema)


def _seeds_with(final: pl.DataFrame, settings: pl.DataFrame, extra: list[str]) -> pl.DataFrame:
    """Per-seed η and success, grouped also by the ``extra`` settings."""
    joined = final.join(settings, on="file", how="left")
    parts = [per_seed(group).with_columns(
        *[pl.lit(v, dtype=pl.String).alias(k) for k, v in zip(extra, key, strict=True)])
        for key, group in joined.group_by(extra, maintain_order=True)]
    return pl.concat(parts, how="diagonal") if parts else pl.DataFrame()


def _points(data: pl.DataFrame, x: str, line: str) -> pl.DataFrame:
    """The figure's points: per line and x, η's mean and range over seeds."""
    return (data.group_by([line, x]).agg(seeds=pl.len(), eta=pl.col("eta").mean(),
                                         eta_min=pl.col("eta").min(),
                                         eta_max=pl.col("eta").max())
            .sort([line, x]))


def _line_figure(points: pl.DataFrame, x: str, line: str, xlabel: str, title: str,
                 stem: Path, formats: Iterable[str]) -> list[Path]:
    """The figure (png, pdf) and its points as a table (``formats``) at ``stem``."""
    plt = pyplot()

    fig, ax = plt.subplots(figsize=(5.6, 3.8))
    for key, group in points.group_by(line, maintain_order=True):
        ax.plot(group[x].to_numpy(), group["eta"].to_numpy(), marker="o", label=str(key[0]))
    ax.set(xlabel=xlabel, ylabel="return per kbit", title=title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    rows = [[str(r[line]), f"{r[x]:g}", str(r["seeds"]),
             f"{r['eta']:.3g} [{r['eta_min']:.3g}, {r['eta_max']:.3g}]"]
            for r in points.iter_rows(named=True)]
    table = TextTable(headers=[line, x, "seeds", "return per kbit: mean [min, max] over seeds"],
                      right=[False, True, True, True], rows=rows)
    return write_table(table, points, stem, formats) + save(fig, stem)


def per_figure(final: pl.DataFrame, settings: pl.DataFrame, out_dir: Path,
               formats: Iterable[str] = FORMATS) -> list[Path]:
    """η against the fixed packet error rate, one line per method (its own selector); needs
    ``channel=fixed_per`` evaluations at two or more ``channel.per`` values."""
    seeds = _seeds_with(final, settings, ["channel", "per"])
    if seeds.height == 0:
        return []
    own = seeds.filter((pl.col("channel") == "fixed_per") & (pl.col("selector") == pl.col(
        "method").replace_strict(OWN_SELECTOR, default="policy")))
    if own.height == 0 or own["per"].n_unique() < 2:
        return []
    own = own.with_columns(pl.col("per").cast(pl.Float64))
    return _line_figure(_points(own, "per", "method"), "per", "method", "packet error rate",
                        "Fig. per", out_dir / "per", formats)


def ablation_figures(final: pl.DataFrame, settings: pl.DataFrame, out_dir: Path,
                     formats: Iterable[str] = FORMATS,
                     only: str | None = None) -> dict[str, list[Path]]:
    """For each ablation family (or ``only`` that one) with two or more WM-CDT variants: η
    against the horizon H."""
    seeds = _seeds_with(final.filter(pl.col("method") == "wmcdt"), settings,
                        ["twin_variant", "encoder_variant", "horizon"])
    out: dict[str, list[Path]] = {}
    if seeds.height == 0:
        return out
    seeds = seeds.with_columns(pl.col("horizon").cast(pl.Int64, strict=False))
    for name, column in ABLATIONS.items():
        if only is not None and name != only:
            continue
        # the other two families at their defaults, so that each figure varies one thing
        others = [pl.col(c) == DEFAULTS[c] for c in ABLATIONS.values() if c != column]
        family = seeds.filter(*others)
        if family.height and family[column].n_unique() >= 2:
            out[name] = _line_figure(_points(family, "horizon", column), "horizon", column,
                                     "imagination horizon H", f"ablation: {name}",
                                     out_dir / f"ablation_{name}", formats)
    return out
