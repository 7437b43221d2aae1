"""What a run will need before it starts: memory, estimated from its settings.

The main process keeps every evaluated candidate (the cache that makes a resumed run
exact, and that goes into each checkpoint); each worker holds one Pymunk space of at most
:data:`pymrecon.parallel.chunks.MAX_SPACE_CANDIDATES` candidates. The per-item figures
are measured (``python tools/bench_memory.py`` prints them) and rounded up.
"""

from __future__ import annotations

from pathlib import Path

from pymrecon.parallel.chunks import MAX_SPACE_CANDIDATES, spaces_for

MB = 1 << 20
#: Resident memory of a process that has loaded pymrecon (numpy, numba, pymunk, deap;
#: measured: about 150 MB).
PROCESS_BYTES = 250 * MB
#: The cache entry of one evaluated candidate (its genes and its evaluation record:
#: residuals, moved genes), with its share of a checkpoint being written (its row and its
#: JSON text), for n genes: bytes = a + b n (measured: 1.6 kB for 9 genes with a penalised
#: number as the evaluation; the record adds about 0.7 kB: a peak of 429 MB instead of
#: 375 MB for 80 000 evaluations of 8 genes, tools/bench_memory.py's estimate run).
EVALUATION_BYTES = (1000, 200)
#: One candidate's two bodies, shapes and rows in a Pymunk space, and its search record
#: (measured: about 9 kB).
SPACE_CANDIDATE_BYTES = 40_000
#: Refused above this fraction of the memory available.
USABLE_FRACTION = 0.8


def available_memory_bytes() -> int | None:
    """Memory available to new work (Linux ``MemAvailable``), or None where unknown."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def estimate_memory_bytes(
    genes: int,
    population: int,
    generations: int,
    refine_evaluations: int,
    evaluation_spaces: int,
    workers: int,
) -> int:
    """Peak resident memory of a reconstruction, all its processes together (bytes)."""
    evaluations = population * (generations + 1) + refine_evaluations
    per_evaluation = EVALUATION_BYTES[0] + EVALUATION_BYTES[1] * genes
    space = min(MAX_SPACE_CANDIDATES, -(-population // spaces_for(population, evaluation_spaces)))
    main = PROCESS_BYTES + evaluations * per_evaluation + population * SPACE_CANDIDATE_BYTES
    if workers <= 1:
        return main + space * SPACE_CANDIDATE_BYTES
    return main + workers * (PROCESS_BYTES + space * SPACE_CANDIDATE_BYTES)


def gib(n_bytes: float) -> str:
    return f"{n_bytes / (1 << 30):.1f} GB"
