"""An independent referee for traces: replays a ``mrta-trace/1`` object and checks every rule of
docs/problem.md, section 1 from the records alone (it shares no code with the simulator but the
distances)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mrta import Scenario

EPS = 1e-9


def check_trace(trace: dict[str, Any]) -> None:
    """Assert that the trace obeys range, payload, demand, deadline and depot rules, and that
    the reported completion equals a recount from the decisions."""
    sc = trace["scenario"]
    sc = sc if isinstance(sc, Scenario) else Scenario.from_dict(sc)
    dist, v = sc.distances(), sc.speed
    n_r, n_t = sc.n_robots, sc.n_tasks
    node = [0] * n_r
    arrival = [0.0] * n_r
    payload = [sc.capacity] * n_r
    used = [0.0] * n_r  # km travelled since the last depot visit
    unreserved = sc.demand.astype(int).copy()
    delivered = np.zeros(n_t, dtype=int)
    last_time = 0.0
    for k, rec in enumerate(trace["decisions"]):
        r, t, a, q, t2 = rec["robot"], rec["time"], rec["action"], rec["delivered"], rec["arrival"]
        where = f"decision {k} (robot {r}, t={t})"
        assert 0 <= r < n_r and 0 <= a <= n_t, where
        assert t >= last_time - EPS, f"{where}: decisions out of time order"
        last_time = t
        assert math.isclose(t, arrival[r], rel_tol=0, abs_tol=EPS), (
            f"{where}: robot decides at {t} but arrived at {arrival[r]}"
        )
        if a == 0:
            assert q == 0, f"{where}: delivered {q} at the depot"
            if node[r] == 0:
                assert t2 > t, f"{where}: waiting must end strictly later"
            else:
                assert math.isclose(t2, t + dist[node[r], 0] / v, rel_tol=1e-12, abs_tol=EPS)
                used[r] += dist[node[r], 0]
                assert used[r] <= sc.range + EPS, f"{where}: range exceeded ({used[r]} km)"
            used[r] = 0.0
            payload[r] = sc.capacity
        else:
            i = a - 1
            assert payload[r] > 0, f"{where}: robot has no payload"
            assert unreserved[i] > 0, f"{where}: task {a} is fully reserved"
            assert q == min(payload[r], unreserved[i]), f"{where}: reserves {q}"
            unreserved[i] -= q
            delivered[i] += q
            payload[r] -= q
            assert 0 <= payload[r] <= sc.capacity
            assert delivered[i] <= sc.demand[i], f"{where}: task {a} over-served"
            assert math.isclose(t2, t + dist[node[r], a] / v, rel_tol=1e-12, abs_tol=EPS)
            assert t2 <= sc.deadline[i] + EPS, f"{where}: task {a} served after its deadline"
            used[r] += dist[node[r], a]
            assert used[r] + dist[a, 0] <= sc.range + EPS, f"{where}: cannot get home"
        node[r] = a
        arrival[r] = t2
    assert all(n == 0 for n in node), f"robots not home at the end: {node}"
    completed = [i + 1 for i in range(n_t) if delivered[i] == sc.demand[i]]
    assert completed == list(trace["completed"]), "completed list differs from a recount"
    assert math.isclose(trace["completion_rate"], len(completed) / n_t)
