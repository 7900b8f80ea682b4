"""The one place the report's figures get a backend and are written (PNG and PDF)."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (reports run without a display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, stem: Path, dpi: int = 150) -> list[Path]:
    """Write ``fig`` as ``stem``.png and ``stem``.pdf, close it, return both paths."""
    paths = [stem.with_suffix(".png"), stem.with_suffix(".pdf")]
    for path in paths:
        fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return paths
