"""Every report table in the formats ``wmcdt report --format`` names: Markdown (to read), CSV
(the raw numbers, for further analysis) and LaTeX (booktabs, to paste into a paper).

A part builds one :class:`TextTable` of display cells and hands it, with the frame of raw
numbers behind it, to :func:`write_table`; the cells are rendered once, so the three formats
never disagree on rounding.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import polars as pl

FORMATS = ("md", "csv", "tex")
MISSING = "—"

# Unicode that the report's cells use, as LaTeX text-mode-safe markup (math where needed).
_LATEX = {
    "\\": r"\textbackslash{}", "|": r"\textbar{}", "&": r"\&", "%": r"\%", "$": r"\$",
    "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "±": r"$\pm$", "≥": r"$\geq$", "≤": r"$\leq$", "×": r"$\times$", "−": "$-$", "—": "---",
    "–": "--", "η": r"$\eta$", "α": r"$\alpha$", "ρ": r"$\rho$", "τ": r"$\tau$",
    "Ω": r"$\Omega$", "∂": r"$\partial$", "‖": r"$\|$", "→": r"$\to$", "µ": r"$\mu$",
    "√": r"$\surd$", "·": r"$\cdot$",
}


@dataclass(frozen=True)
class TextTable:
    """Display cells of one table: ``right[i]`` right-aligns column i (numbers)."""

    headers: Sequence[str]
    rows: Sequence[Sequence[str]]
    right: Sequence[bool] = field(default=())
    note: str = ""

    def __post_init__(self):
        if self.right and len(self.right) != len(self.headers):
            raise ValueError("right must give one alignment per header")
        if any(len(row) != len(self.headers) for row in self.rows):
            raise ValueError("every row needs one cell per header")

    def aligned_right(self, i: int) -> bool:
        return bool(self.right[i]) if self.right else False


def parse_formats(text: str) -> tuple[str, ...]:
    """``"md,csv"`` → ``("md", "csv")``; raises ValueError naming an unknown format."""
    chosen = tuple(dict.fromkeys(part.strip().lower() for part in text.split(",") if part.strip()))
    unknown = [f for f in chosen if f not in FORMATS]
    if unknown or not chosen:
        raise ValueError(f"unknown table format {', '.join(unknown) or repr(text)}; choose from "
                         f"{','.join(FORMATS)}")
    return chosen


def markdown(table: TextTable) -> str:
    """A GitHub Markdown table (``|`` in cells escaped), then the note if any."""
    rule = ["---:" if table.aligned_right(i) else "---" for i in range(len(table.headers))]
    lines = [list(table.headers), rule, *[[c.replace("|", r"\|") for c in row]
                                          for row in table.rows]]
    text = "\n".join("| " + " | ".join(line) + " |" for line in lines) + "\n"
    return text + (f"\n{table.note}\n" if table.note else "")


def latex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters and the report's Unicode made safe."""
    return "".join(_LATEX.get(ch, ch) for ch in text)


def latex(table: TextTable) -> str:
    """A booktabs ``tabular`` (needs ``\\usepackage{booktabs}``); the note as a comment."""
    spec = "".join("r" if table.aligned_right(i) else "l" for i in range(len(table.headers)))
    body = [" & ".join(latex_escape(c) for c in row) + r" \\" for row in table.rows]
    note = [f"% {line}" for line in table.note.splitlines()] if table.note else []
    return "\n".join([*note, rf"\begin{{tabular}}{{{spec}}}", r"\toprule",
                      " & ".join(latex_escape(h) for h in table.headers) + r" \\", r"\midrule",
                      *body, r"\bottomrule", r"\end{tabular}", ""])


def write_csv(frame: pl.DataFrame, path: Path) -> None:
    """The raw numbers; NaN is written as an empty field, nested columns as JSON-ish text."""
    floats = [name for name, dtype in frame.schema.items() if dtype.is_float()]
    nested = [name for name, dtype in frame.schema.items() if dtype.is_nested()]
    frame = frame.with_columns(pl.col(floats).fill_nan(None),
                               *[pl.col(n).cast(pl.List(pl.String)).list.join(";")
                                 for n in nested])
    frame.write_csv(path)


def write_table(table: TextTable, raw: pl.DataFrame, stem: Path,
                formats: Iterable[str] = FORMATS) -> list[Path]:
    """Write ``stem``.md / .csv / .tex for the chosen ``formats``; return the paths."""
    writers = {"md": lambda p: p.write_text(markdown(table)),
               "csv": lambda p: write_csv(raw, p),
               "tex": lambda p: p.write_text(latex(table))}
    paths = []
    for fmt in formats:
        path = stem.with_suffix(f".{fmt}")
        writers[fmt](path)
        paths.append(path)
    return paths
