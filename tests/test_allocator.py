"""The ``allocator`` setting (wmcdt_cli/allocator.py): glibc keeps freed blocks in its heap."""

from __future__ import annotations

import subprocess
import sys

import pytest

from wmcdt_cli.allocator import MMAP_THRESHOLD_BYTES, _glibc, use_allocator
from wmcdt_cli.cli import app

# One fresh process per setting: mallopt changes the whole process and cannot be undone. The
# script frees a 16 MiB tensor and reports (mapped bytes while it lived, heap bytes free after).
PROBE = """
import ctypes, sys
import torch
from wmcdt_cli.allocator import use_allocator

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks",
                "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = MallInfo2
print(use_allocator(sys.argv[1]))
before = libc.mallinfo2().hblkhd
block = torch.empty(4 * 2**20, dtype=torch.float32)
mapped = libc.mallinfo2().hblkhd - before
del block
print(mapped, libc.mallinfo2().fordblks)
"""


def _probe(name: str) -> tuple[str, int, int]:
    out = subprocess.run([sys.executable, "-c", PROBE, name], capture_output=True, text=True,
                         check=True).stdout.split()
    return out[0], int(out[1]), int(out[2])


@pytest.mark.skipif(_glibc() is None, reason="mallopt is glibc's")
def test_retain_serves_a_large_tensor_from_the_heap_and_keeps_it_after_the_free():
    size = 16 * 2**20
    assert size < MMAP_THRESHOLD_BYTES
    applied, mapped, free = _probe("retain")
    assert applied == "True" and mapped == 0 and free >= size
    applied, mapped, free = _probe("system")  # glibc's default: a fresh mapping, then unmapped
    assert applied == "False" and mapped >= size and free < size


def test_an_unknown_allocator_is_refused_before_anything_is_set():
    with pytest.raises(ValueError, match="retain, system"):
        use_allocator("jemalloc")


def test_train_refuses_an_unknown_allocator_in_one_line(runner, tmp_path):
    result = runner.invoke(app, ["train", "experiment=smoke", "allocator=tcmalloc",
                                 f"runs_root={tmp_path}"])
    assert result.exit_code == 2 and "Traceback" not in result.output, result.output
    assert "allocator=tcmalloc; choose one of retain, system" in result.stderr
    assert not any(tmp_path.iterdir())  # refused before the run directory was made
