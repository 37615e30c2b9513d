"""What the paper reports: its Table I of computing times, data about the paper in one place.

The figures are keyed by the registry name of the method the paper timed (``bigcam``,
``bigmrta``, ``capam``, ``feasrnd``). The paper's BiG-CAM ran on the reduced ("nearest")
bigraph at every size it timed, so ``bigcam-nearest`` is compared with the same figures
(:data:`TIMED_AS`). How the report and the plots use them: docs/evaluation.md.

    >>> table_i(50, 6, "bigmrta")
    (0.28, 0.004)
    >>> table_i(50, 6, "bigcam-nearest") == table_i(50, 6, "bigcam")
    True
"""

from __future__ import annotations

#: The paper's Table I: (N_T, N_R) -> method -> (total decision time per episode, s; time per
#: decision, s), on a Xeon CPU.
TABLE_I: dict[tuple[int, int], dict[str, tuple[float, float]]] = {
    (50, 6): {
        "bigcam": (0.67, 0.007),
        "bigmrta": (0.28, 0.004),
        "capam": (0.20, 0.003),
        "feasrnd": (0.002, 2e-5),
    },
    (50, 12): {
        "bigcam": (1.3, 0.007),
        "bigmrta": (0.7, 0.006),
        "capam": (0.28, 0.002),
        "feasrnd": (0.002, 1.6e-4),
    },
    (100, 12): {
        "bigcam": (2.26, 0.012),
        "bigmrta": (1.6, 0.007),
        "capam": (0.64, 0.004),
        "feasrnd": (0.003, 1.7e-5),
    },
    (100, 24): {
        "bigcam": (5.47, 0.012),
        "bigmrta": (4.7, 0.009),
        "capam": (0.92, 0.004),
        "feasrnd": (0.005, 1.8e-5),
    },
    (250, 30): {
        "bigcam": (12.99, 0.02),
        "bigmrta": (23.2, 0.07),
        "capam": (3.03, 0.009),
        "feasrnd": (0.006, 1.8e-5),
    },
    (250, 60): {
        "bigcam": (38.15, 0.04),
        "bigmrta": (67.10, 0.2),
        "capam": (6.39, 0.009),
        "feasrnd": (0.013, 1.8e-5),
    },
    (500, 60): {
        "bigcam": (91.9, 0.09),
        "bigmrta": (174.4, 0.40),
        "capam": (25.5, 0.03),
        "feasrnd": (0.012, 1.9e-5),
    },
    (500, 120): {
        "bigcam": (192.0, 0.11),
        "bigmrta": (464.0, 0.90),
        "capam": (35.6, 0.03),
        "feasrnd": (0.014, 1.9e-5),
    },
}

#: Registry names compared with another method's figures: the paper's BiG-CAM is the reduced
#: ("nearest") bigraph one.
TIMED_AS: dict[str, str] = {"bigcam-nearest": "bigcam"}


def paper_method(name: str) -> str | None:
    """The Table I method a registry name is compared with (None if the paper has none)."""
    method = TIMED_AS.get(name, name)
    return method if any(method in row for row in TABLE_I.values()) else None


def table_i(n_tasks: int, n_robots: int, name: str) -> tuple[float, float] | None:
    """(total s per episode, s per decision) of the paper for ``name`` at N_T x N_R, or None."""
    method = paper_method(name)
    if method is None:
        return None
    return TABLE_I.get((n_tasks, n_robots), {}).get(method)


def as_json() -> dict[str, dict[str, dict[str, float]]]:
    """Table I as JSON: ``{"50x6": {"bigmrta": {"total_s": ..., "per_decision_s": ...}}}``."""
    return {
        f"{n_t}x{n_r}": {m: {"total_s": v[0], "per_decision_s": v[1]} for m, v in row.items()}
        for (n_t, n_r), row in TABLE_I.items()
    }
