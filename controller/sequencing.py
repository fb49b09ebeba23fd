"""The order a round's holes are drilled in: the least total boom move time, cut first.

The cost of going from one hole to the next is the time of the boom's move between their IK
joints: Ruckig's time-optimal, jerk-limited, synchronised move from rest to rest. For such a
move the synchronised duration is the slowest joint's own minimal time (every other joint can
be slowed to it), so

    T_ij = max_k τ(|q_j,k − q_i,k|; v_k, a_k, j_k)

with τ the third-order (jerk-limited) rest-to-rest time of one joint over a distance d:

    t_a(w) = w/a + a/j   if w ≥ a²/j,   else 2 √(w/j)      (time to reach speed w and back to 0)
    D(w)   = w t_a(w)                                        (distance of that, no cruise)
    τ(d)   = d/v + t_a(v)                  if d ≥ D(v)         (cruise at v)
           = 2 (w/a + a/j), w = a/2 (−a/j + √(a²/j² + 4d/a))  if d ≥ 2a³/j²
           = 4 (d / 2j)^(1/3)                                   otherwise

(tests/controller/test_sequencing.py checks it against Ruckig). A move that would pass too
near the face goes via the boom telescope pulled back (:mod:`controller.sequencer.moves`); the
order's move time is taken from the real moves, and edges that need the detour are priced so
and the order solved again.

The order is an open path from the boom's start pose through every hole (an asymmetric
travelling-salesman path), with precedences by hole type as drillers keep them: the cut and its
relief holes first, the stoping holes, then contour and lifters (:data:`DEFAULT_RANKS`); a hole
is never drilled before every hole of a lower rank. Solved exactly by Held-Karp dynamic
programming, restricted to the orders the ranks allow, for up to :data:`EXACT_MAX_HOLES` holes;
above that, rank by rank, each an open path from where the last one ended, by OR-Tools' routing
solver (guided local search, :data:`SOLVER_TIME_S` in all).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Literal

import numpy as np

from controller.plans import Plan
from controller.rig_model import RigModel

SequenceMethod = Literal["plan", "optimal"]

DEFAULT_RANKS: Mapping[str, int] = {
    "cut": 0,
    "relief": 0,
    "stoping": 1,
    "undefined": 1,
    "contour": 2,
    "lifter": 2,
}
"""Hole type → rank: lower ranks are drilled first (cut and relief open the round; the contour
and lifters, whose accuracy matters most, come last once the face is quiet)."""

EXACT_MAX_HOLES = 15
"""Held-Karp is 2ⁿ n² steps: 15 holes take about a second; above, the routing solver."""

NO_MOVE_S = 1e6
"""The price of a move the workspace check finds no path for: an order never takes it."""

PRICING_STEP_S = 0.25
"""The sequence prices a move's detour from its clearance every 0.25 s (the controller checks
every 50 ms before it moves; a detour missed here only costs time, never safety)."""

SOLVER_TIME_S = 0.6
"""The routing solver's whole time budget (the check of a 150-hole plan stays under 1 s)."""

REPRICE_ROUNDS_EXACT = 10
REPRICE_ROUNDS = 3
"""Solve, price the chosen order's detours, solve again: at most this many times (exact
solutions are cheap; the routing solver's budget is shared between its rounds)."""


def format_ranks(ranks: Mapping[str, int]) -> str:
    """Ranks as :func:`parse_ranks` reads them: the types of each rank, first rank first
    (``cut,relief;stoping,undefined;contour,lifter`` for :data:`DEFAULT_RANKS`)."""
    return ";".join(
        ",".join(sorted(t for t, r in ranks.items() if r == k)) for k in sorted(set(ranks.values()))
    )


def parse_ranks(text: str) -> dict[str, int]:
    """``"cut,relief;stoping,undefined;contour,lifter"`` → rank per type (``;`` between ranks)."""
    ranks: dict[str, int] = {}
    for rank, group in enumerate(text.split(";")):
        for name in group.split(","):
            name = name.strip()
            if not name:
                continue
            if name not in DEFAULT_RANKS:
                raise ValueError(
                    f"precedence: unknown hole type {name!r}; expected one of "
                    + ", ".join(DEFAULT_RANKS)
                )
            if name in ranks:
                raise ValueError(f"precedence: hole type {name!r} given twice")
            ranks[name] = rank
    missing = [t for t in DEFAULT_RANKS if t not in ranks]
    if missing:
        raise ValueError("precedence: every hole type needs a rank; missing " + ", ".join(missing))
    return ranks


def move_time_s(rig: RigModel, q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
    """Rest-to-rest synchronised move time (s) between joint vectors, broadcast over leading
    axes: ``max_k τ_k(|Δq_k|)`` (module docstring)."""
    d = np.abs(np.asarray(q_to, dtype=np.float64) - np.asarray(q_from, dtype=np.float64))
    v = np.array([j.velocity_max for j in rig.joints])
    a = np.array([j.acceleration_max for j in rig.joints])
    jk = np.array([j.jerk_max for j in rig.joints])
    return np.asarray(_tau(d, v, a, jk).max(axis=-1))


def _t_acc(w: np.ndarray, a: np.ndarray, j: np.ndarray) -> np.ndarray:
    return np.where(w >= a * a / j, w / a + a / j, 2.0 * np.sqrt(np.maximum(w, 0.0) / j))


def _tau(d: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray) -> np.ndarray:
    ta_v = _t_acc(v, a, j)
    cruise = d / v + ta_v
    w_a = 0.5 * a * (-a / j + np.sqrt((a / j) ** 2 + 4.0 * d / a))
    reach_a = 2.0 * (w_a / a + a / j)
    no_a = 4.0 * np.cbrt(d / (2.0 * j))
    return np.where(d >= v * ta_v, cruise, np.where(d >= 2.0 * a**3 / j**2, reach_a, no_a))


@dataclass(frozen=True)
class HoleOrder:
    order: list[int]
    """Indices into the holes given, in drilling order."""
    move_s: float
    """Total move time of that order from the start pose (the solver's costs)."""
    method: str
    """``plan``, ``held-karp`` (proven optimal under the ranks), ``held-karp, unproven`` (the
    detours' repricing had not settled) or ``or-tools``."""


def order_holes(
    cost_s: np.ndarray,
    start_s: np.ndarray,
    ranks: Sequence[int],
    method: SequenceMethod = "optimal",
    time_s: float = SOLVER_TIME_S,
) -> HoleOrder:
    """The drilling order: ``cost_s[i, j]`` the move from hole i to hole j, ``start_s[j]`` from
    the start pose to hole j, ``ranks[i]`` hole i's precedence rank."""
    n = len(start_s)
    rank = np.asarray(ranks, dtype=np.int64)
    if method == "plan" or n <= 1:
        order = list(range(n))
        return HoleOrder(order, path_cost(cost_s, start_s, order), "plan")
    if n <= EXACT_MAX_HOLES:
        order = _held_karp(cost_s, start_s, rank)
        return HoleOrder(order, path_cost(cost_s, start_s, order), "held-karp")
    order = []
    levels = sorted(set(rank.tolist()))
    for level in levels:
        members = [i for i in range(n) if rank[i] == level]
        first = start_s if not order else cost_s[order[-1]]
        budget = time_s * len(members) / n
        sub = _routing_path(cost_s[np.ix_(members, members)], first[members], budget)
        order += [members[k] for k in sub]
    return HoleOrder(order, path_cost(cost_s, start_s, order), "or-tools")


def path_cost(cost_s: np.ndarray, start_s: np.ndarray, order: Sequence[int]) -> float:
    if not order:
        return 0.0
    legs = [cost_s[a, b] for a, b in pairwise(order)]
    return float(start_s[order[0]] + sum(legs))


def held_karp(cost_s: np.ndarray, start_s: np.ndarray, ranks: Sequence[int]) -> float:
    """The least move time over every order the ranks allow (a proven bound: exact)."""
    order = _held_karp(cost_s, start_s, np.asarray(ranks, dtype=np.int64))
    return path_cost(cost_s, start_s, order)


def _held_karp(cost_s: np.ndarray, start_s: np.ndarray, rank: np.ndarray) -> list[int]:
    """Held-Karp over subsets: ``best[S, j]`` the least time to visit S ending at j ∈ S,

        best[{j}, j] = start[j],   best[S ∪ {j}, j] = min_{i ∈ S} best[S, i] + c[i, j]

    where j may join S only once every hole of a lower rank is in S."""
    n = len(start_s)
    full = (1 << n) - 1
    need = np.array(
        [sum(1 << i for i in range(n) if rank[i] < rank[j]) for j in range(n)], dtype=np.int64
    )
    best = np.full((1 << n, n), np.inf)
    came = np.full((1 << n, n), -1, dtype=np.int64)
    for j in range(n):
        if need[j] == 0:
            best[1 << j, j] = start_s[j]
    bits = 1 << np.arange(n)
    for mask in range(1, full + 1):
        row = best[mask]
        if not np.isfinite(row).any():
            continue
        # from every end i in mask to every j not in mask that the ranks allow
        options = row[:, None] + cost_s  # (i, j)
        i_best = np.argmin(options, axis=0)
        t_best = options[i_best, np.arange(n)]
        allowed = ((mask & bits) == 0) & ((mask & need) == need)
        for k in np.flatnonzero(allowed):
            nxt = mask | (1 << int(k))
            if t_best[k] < best[nxt, k]:
                best[nxt, k] = t_best[k]
                came[nxt, k] = i_best[k]
    j = int(np.argmin(best[full]))
    order, mask = [], full
    while j >= 0:
        order.append(j)
        i = int(came[mask, j])
        mask &= ~(1 << j)
        j = i
    return order[::-1]


def _routing_path(cost_s: np.ndarray, start_s: np.ndarray, time_s: float) -> list[int]:
    """An open path from a start through every node, by OR-Tools (guided local search)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n = len(start_s)
    # nodes: 0 the start, 1..n the holes, n+1 a free end (every hole reaches it at no cost)
    ms = np.zeros((n + 2, n + 2), dtype=np.int64)
    ms[0, 1 : n + 1] = np.round(start_s * 1000.0)
    ms[1 : n + 1, 1 : n + 1] = np.round(cost_s * 1000.0)
    ms[0, n + 1] = 10**9  # the path visits every hole before it ends
    manager = pywrapcp.RoutingIndexManager(n + 2, 1, [0], [n + 1])
    routing = pywrapcp.RoutingModel(manager)
    # the matrix in C++ (RegisterTransitMatrix): no Python call per arc the search looks at
    routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitMatrix(ms.tolist()))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    )
    params.time_limit.FromMilliseconds(max(50, round(time_s * 1000)))
    solution = routing.SolveWithParameters(params)
    if solution is None:
        return list(range(n))  # no solution in time: the plan's order (never seen)
    order, index = [], solution.Value(routing.NextVar(routing.Start(0)))
    while not routing.IsEnd(index):
        order.append(manager.IndexToNode(index) - 1)
        index = solution.Value(routing.NextVar(index))
    return order


@dataclass(frozen=True)
class PlannedSequence:
    ids: list[str]
    """The holes' ids in drilling order (holes no move reaches last, in the plan's order)."""
    move_s: float
    """Total time of the real moves (Ruckig, with the workspace check's detours) in that order,
    from the start pose."""
    plan_order_move_s: float
    """The same in the plan's order: what the sequence saves."""
    method: str


def sequence_holes(
    rig: RigModel,
    ids: Sequence[str],
    collars_m: np.ndarray,
    toes_m: np.ndarray,
    types: Sequence[str],
    method: SequenceMethod = "optimal",
    ranks: Mapping[str, int] = DEFAULT_RANKS,
    q_start: np.ndarray | None = None,
    paper_faithful: bool = False,
) -> PlannedSequence:
    """The drilling order of a plan's holes (rig frame), and its move time against the plan's,
    between the joints the round drills them from (``paper_faithful``: no feed reserve)."""
    from controller.reach import check_holes, feed_reserve_m
    from controller.sequencer.moves import plan_moves
    from controller.workspace import fit_face

    collars = np.asarray(collars_m, dtype=np.float64).reshape(-1, 3)
    toes = np.asarray(toes_m, dtype=np.float64).reshape(-1, 3)
    reach = check_holes(
        rig, list(ids), collars, toes, reserve_m=feed_reserve_m(rig, paper_faithful)
    )
    ok = [k for k, r in enumerate(reach) if r.reachable]
    rest = [k for k, r in enumerate(reach) if not r.reachable]
    q = np.array([reach[k].joints for k in ok]).reshape(-1, len(rig.joints))
    start = np.zeros(len(rig.joints)) if q_start is None else np.asarray(q_start, dtype=float)
    start = np.clip(start, rig.q_min, rig.q_max)
    face = fit_face(collars, toes)
    cost = move_time_s(rig, q[:, None, :], q[None, :, :])
    first = move_time_s(rig, start[None, :], q)
    rank = [ranks.get(types[k], ranks.get("undefined", 0)) for k in ok]
    real: dict[tuple[int, int], float] = {}

    def true_cost(order: Sequence[int]) -> float:
        """The real moves along ``order``; edges whose detour costs more are repriced."""
        total, q_from, a = 0.0, start, -1
        for b in order:
            key = (a, b)
            if key not in real:
                moves, _ = plan_moves(rig, face, q_from, q[b], PRICING_STEP_S)
                # a move no path makes (the controller would skip the hole): never chosen
                real[key] = sum(m.duration_s for m in moves) if moves else NO_MOVE_S
            total += real[key]
            q_from, a = q[b], b
        return total

    chosen = order_holes(cost, first, rank, "plan")
    if method == "optimal" and len(ok) > 1:
        rounds = REPRICE_ROUNDS_EXACT if len(ok) <= EXACT_MAX_HOLES else REPRICE_ROUNDS
        repriced = True
        for _ in range(rounds):
            chosen = order_holes(cost, first, rank, "optimal", SOLVER_TIME_S / rounds)
            true_cost(chosen.order)
            repriced = False
            for (a, b), t in real.items():
                c = first if a < 0 else cost[a]
                if t > float(c[b]) + 1e-6:
                    c[b] = t
                    repriced = True
            if not repriced:
                break
        if repriced and chosen.method == "held-karp":
            # the last order's detours changed its price after it was chosen: not proven
            chosen = HoleOrder(chosen.order, chosen.move_s, "held-karp, unproven")
    plan_s = true_cost(list(range(len(ok))))
    move_s = true_cost(chosen.order)
    plan_keeps_ranks = all(a <= b for a, b in pairwise(rank))
    if method == "optimal" and move_s > plan_s and plan_keeps_ranks:
        chosen, move_s = HoleOrder(list(range(len(ok))), plan_s, "plan"), plan_s
    return PlannedSequence(
        [ids[ok[k]] for k in chosen.order] + [ids[k] for k in rest],
        move_s,
        plan_s,
        chosen.method,
    )


def sequence_plan(
    rig: RigModel,
    plan: Plan,
    method: SequenceMethod = "optimal",
    ranks: Mapping[str, int] = DEFAULT_RANKS,
    paper_faithful: bool = False,
) -> PlannedSequence:
    """:func:`sequence_holes` for a plan in the rig frame."""
    return sequence_holes(
        rig,
        [h.id for h in plan.holes],
        plan.collars_m(),
        plan.toes_m(),
        [h.type or "undefined" for h in plan.holes],
        method,
        ranks,
        paper_faithful=paper_faithful,
    )


def in_order(plan: Plan, ids: Sequence[str]) -> Plan:
    """The plan with its holes in the order ``ids`` gives (every hole once)."""
    by_id = {h.id: h for h in plan.holes}
    if sorted(ids) != sorted(by_id):
        raise ValueError("the order must name every hole of the plan once")
    return plan.model_copy(update={"holes": [by_id[i] for i in ids]})


def describe(seq: PlannedSequence) -> str:
    """One line for a person: the order, how it was found, its move time against the plan's."""
    how = {
        "plan": "the plan's order",
        "held-karp": "least move time, proven (Held-Karp)",
        "held-karp, unproven": "Held-Karp; its detours were still being priced",
        "or-tools": "OR-Tools routing",
    }[seq.method]
    return (
        f"drilling order ({how}): {' '.join(seq.ids)}; boom moves {seq.move_s:.1f} s "
        f"(plan order {seq.plan_order_move_s:.1f} s)"
    )
