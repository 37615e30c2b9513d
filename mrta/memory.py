"""Size guard: refuse, up front, a scenario whose arrays would not fit in memory.

A run never dies of an out-of-memory crash: ``check_fits`` estimates the bytes an episode needs
(distances, the per-robot x per-task arrays of the state, the incentive's and matcher's
temporaries) and raises a ValueError naming the need and what is available.
"""

from __future__ import annotations

import os

#: Bytes per (N_T + 1)^2 node pair: distances and travel times (float64).
NODE_PAIR_BYTES = 16
#: Bytes per robot-task pair: arrival, range margin (float64), mask (bool), and room for an
#: incentive's and a matcher's float64 temporaries (about 4 more matrices).
EDGE_BYTES = 8 * 2 + 1 + 8 * 4
#: Keep this fraction of the available memory free.
HEADROOM = 0.8


def episode_bytes(n_tasks: int, n_robots: int) -> int:
    """Estimated peak bytes of one MRTA-CT episode of this size."""
    return int((n_tasks + 1) ** 2 * NODE_PAIR_BYTES + n_tasks * n_robots * EDGE_BYTES)


def available_bytes() -> int:
    """Memory available to this process now (MemAvailable, else physical pages), bytes."""
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 1 << 62


def check_fits(n_tasks: int, n_robots: int, available: int | None = None) -> None:
    """Raise ValueError when an episode of this size would need more memory than is free."""
    need = episode_bytes(n_tasks, n_robots)
    have = available_bytes() if available is None else available
    if need > HEADROOM * have:
        raise ValueError(
            f"scenario: {n_tasks} tasks x {n_robots} robots needs about "
            f"{need / 2**30:.1f} GiB of memory, but only {have / 2**30:.1f} GiB "
            "is available: refused before starting"
        )
