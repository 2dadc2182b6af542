"""What the command line shows people: whole tables, and a word before a long first compilation."""

from __future__ import annotations

import os
import sys
from pathlib import Path


def print_table(table, file=None) -> None:
    """Prints a rich table whole: on a terminal (or a pipe, which rich treats as 80 columns)
    narrower than the table, it is printed at its natural width rather than squeezed, so agent and
    column names are never cut or wrapped."""
    from rich.console import Console
    from rich.measure import Measurement

    console = Console(file=file)
    needed = Measurement.get(console, console.options.update(max_width=10_000), table).maximum
    if needed > console.width:
        console = Console(file=file, width=needed)
    console.print(table)


def kernels_compiled() -> bool:
    """Whether numba's on-disk cache already holds the simulator's renderer kernels (the bulk of a
    first run's compile time). Looks where numba caches: NUMBA_CACHE_DIR, else ``__pycache__``
    beside the module."""
    import beyond.sim.renderer as renderer

    source = Path(renderer.__file__).resolve()
    cache_root = os.environ.get("NUMBA_CACHE_DIR")
    # numba keeps a module's cache in <NUMBA_CACHE_DIR>/<package folder>_<hash of its path>/
    pattern = f"{source.stem}.*.nbi"
    if cache_root:
        return any(Path(cache_root).glob(f"{source.parent.name}_*/{pattern}"))
    return any((source.parent / "__pycache__").glob(pattern))


def announce_compilation(stream=None) -> bool:
    """Says once, on stderr, that the first run compiles the kernels (about 20 s); True if it did."""
    if kernels_compiled():
        return False
    print("beyond: compiling the simulator's kernels on this first run (about 20 s; cached afterwards)",
          file=stream or sys.stderr, flush=True)
    return True


def cpu_model() -> str:
    """The CPU's model name (benchmarks print it beside their figures: machines differ)."""
    import platform

    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"
