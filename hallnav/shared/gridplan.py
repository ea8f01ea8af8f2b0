"""Weighted A* over an occupancy-cost grid: paper B's planner, compiled with numba.

The grid is 8-connected. Moving into cell b costs the step's length (1 straight,
sqrt(2) diagonal) times ``cost[b]``; every cost is >= 1 and ``LETHAL`` (inf)
marks a cell no path may enter (NaN counts as lethal too: unknown is not free).
A diagonal step may not cut a corner: both orthogonal cells it passes must be
passable. The start cell is exempt: a robot whose centre lies in inflated space
must still be able to leave it, so its own cost is never paid.

Paper B orders the open list by Eq. 13 with g updated by Eq. 9,
``f(n) = g'(n) + h(n)``, ``g'(n) = 1 + alpha * (g(n) - 1)``. For alpha > 0 that
is weighted A* with weight 1/alpha: with an admissible, consistent h the path
costs at most ``optimal / alpha``; alpha = 1 is standard (optimal) A*, and
alpha = 0 orders by h alone -- greedy best-first, which only says whether the
goal can be reached. (The paper's Eq. 13 prints g, not g'; its text says g' is
what the search uses, so that is what is ordered on here.) The reported cost is
always the true accumulated g of the returned path, never g'.

Two heuristics, both in cells:

* ``"octile"`` (default; the paper says h "is the octile distance"):
  sqrt(2) * min(|dr|, |dc|) + (max - min). It is the exact cost of the
  cheapest move sequence on an all-ones grid, so with costs >= 1 it is
  admissible and consistent without scaling by the grid's minimum cost.
* ``"paper"``: Eq. 12 read literally, 1.414 * h_diagonal + h_straight with
  h_diagonal = min(|dr|, |dc|) (Eq. 10) and h_straight = |dr| + |dc|, the
  Manhattan distance (Eq. 11). Octile subtracts the 2 * min straight steps the
  diagonals replace; this does not, so it overestimates (up to about 2.4x on a
  diagonal) and the bound above is lost: the path may be longer than optimal /
  alpha, traded for fewer expansions. Kept to reproduce the paper.

The search runs in one ``numba.njit`` function with an indexed binary heap over
flat cell indices; ties in f go to the smaller h, then to the earlier update, so
a grid always gives the same path. Alongside it a breadth-first flood from the
goal runs over the cells that can reach it, eight cells per expansion, and
stops once it touches a cell the search has reached. Where the goal sits in a
region the start cannot reach, the search then ends when the goal's region is
exhausted (or the start's), instead of expanding everything the start can
reach; that case is as fast as a typical reachable one. ``astar_python`` is the
same algorithm on ``heapq``: the reference the tests compare with, and the
baseline for the compiled one's speed.

Usage::

    from hallnav.shared.gridplan import astar, warm

    warm()  # at start-up, so the first frame does not pay numba's compile
    path = astar(costmap, start=(100, 100), goal=(30, 170))
    if path is not None:
        print(path.cost, path.expanded, path.cells[-1])
"""

from __future__ import annotations

import heapq
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

LETHAL = np.inf
SQRT2 = math.sqrt(2.0)
HEURISTICS = ("octile", "paper")

# Neighbour order (straight first, then diagonal); fixed, so the search is deterministic.
_DR = (-1, 1, 0, 0, -1, -1, 1, 1)
_DC = (0, 0, -1, 1, -1, 1, -1, 1)
_STEP = (1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2)
# Flood cells per expansion: a flood cell costs a small part of an expansion, so 8 adds a few per cent
# where the goal is reachable and ends an unreachable search after (the goal's region) / 8 expansions.
_FLOOD_PER_POP = 8


@dataclass(frozen=True)
class GridPath:
    cells: np.ndarray  # (N, 2) int32 (row, col), start first, goal last; read-only
    cost: float  # true accumulated g: sum of step length x cost of the cell entered
    expanded: int  # nodes popped from the open list


def _jit(func: Callable[..., Any]) -> Any:
    """``numba.njit`` with an on-disk cache where one can be written, without one where not.

    numba caches next to the module, else in its user-wide directory; when
    neither is writable it raises at decoration time, which would make this
    module fail to import. Compiling on first call instead costs seconds, not
    correctness.
    """
    try:
        return numba.njit(cache=True, nogil=True)(func)
    except RuntimeError:
        return numba.njit(nogil=True)(func)


def h_diagonal(dr: int, dc: int) -> int:
    """Paper B Eq. 10: the number of diagonal steps toward the goal."""
    return min(abs(dr), abs(dc))


def h_straight(dr: int, dc: int) -> int:
    """Paper B Eq. 11: the Manhattan distance to the goal."""
    return abs(dr) + abs(dc)


def paper_eq12(dr: int, dc: int) -> float:
    """Paper B Eq. 12 read literally, ``1.414 * h_diagonal + h_straight`` (inadmissible)."""
    adr = abs(dr)
    adc = abs(dc)
    return 1.414 * min(adr, adc) + (adr + adc)


def octile(dr: int, dc: int) -> float:
    """Octile distance, the cost of the cheapest 8-connected move sequence on an all-ones grid."""
    adr = abs(dr)
    adc = abs(dc)
    lo = min(adr, adc)
    return SQRT2 * lo + (max(adr, adc) - lo)


def g_prime(g: float, alpha: float) -> float:
    """Paper B Eq. 9, the g the open list is ordered on."""
    return 1.0 + alpha * (g - 1.0)


_octile_jit = _jit(octile)
_paper_jit = _jit(paper_eq12)
_g_prime_jit = _jit(g_prime)


@_jit
def _heuristic(code: int, dr: int, dc: int) -> float:
    if code == 0:
        return _octile_jit(dr, dc)
    return _paper_jit(dr, dc)


@_jit
def _before(a: int, b: int, fk: np.ndarray, hk: np.ndarray, sq: np.ndarray) -> bool:
    """Heap order: smaller f, then smaller h, then the earlier update."""
    if fk[a] != fk[b]:
        return fk[a] < fk[b]
    if hk[a] != hk[b]:
        return hk[a] < hk[b]
    return sq[a] < sq[b]


@_jit
def _sift_up(heap: np.ndarray, pos: np.ndarray, i: int, fk: np.ndarray, hk: np.ndarray, sq: np.ndarray) -> None:
    node = heap[i]
    while i > 0:
        up = (i - 1) >> 1
        other = heap[up]
        if not _before(node, other, fk, hk, sq):
            break
        heap[i] = other
        pos[other] = i
        i = up
    heap[i] = node
    pos[node] = i


@_jit
def _sift_down(
    heap: np.ndarray, pos: np.ndarray, i: int, size: int, fk: np.ndarray, hk: np.ndarray, sq: np.ndarray
) -> None:
    node = heap[i]
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        if child + 1 < size and _before(heap[child + 1], heap[child], fk, hk, sq):
            child += 1
        if not _before(heap[child], node, fk, hk, sq):
            break
        heap[i] = heap[child]
        pos[heap[i]] = i
        i = child
    heap[i] = node
    pos[node] = i


@_jit
def _search(flat: np.ndarray, cols: int, start: int, goal: int, alpha: float, hcode: int) -> Any:
    """The search on a flat float64 grid ``cols`` wide with a lethal border; (found, cells, g, expanded).

    The border means no move needs a bounds check; cells come back in the
    unpadded grid's (row, col).
    """
    n = flat.size
    gr = goal // cols
    gc = goal - gr * cols
    offset = (-cols, cols, -1, 1, -cols - 1, -cols + 1, cols - 1, cols + 1)  # _DR, _DC's order

    g = np.full(n, np.inf)
    parent = np.empty(n, np.int32)
    state = np.zeros(n, np.uint8)  # 0 unseen, 1 open, 2 closed
    heap = np.empty(n, np.int32)
    pos = np.empty(n, np.int32)
    fk = np.empty(n)
    hk = np.empty(n)
    sq = np.empty(n, np.int64)
    flooded = np.zeros(n, np.uint8)
    queue = np.empty(n, np.int32)

    sr = start // cols
    g[start] = 0.0
    parent[start] = -1
    hk[start] = _heuristic(hcode, sr - gr, start - sr * cols - gc)
    fk[start] = _g_prime_jit(0.0, alpha) + hk[start]
    sq[start] = 0
    heap[0] = start
    pos[start] = 0
    state[start] = 1
    size = 1
    seq = 0

    flooded[goal] = 1
    queue[0] = goal
    q_head = 0
    q_tail = 1
    flooding = start != goal  # its exhaustion rules out paths of one step or more, not the empty one

    expanded = 0
    while size > 0:
        for _ in range(_FLOOD_PER_POP):
            if not flooding:
                break
            # One cell of the flood from the goal over the cells that can reach it.
            if q_head == q_tail:
                return False, np.empty((0, 2), np.int32), np.inf, expanded  # the goal's region never met the search
            x = queue[q_head]
            q_head += 1
            for k in range(8):
                y = x + offset[k]
                if k >= 4 and not (flat[y - _DC[k]] < LETHAL and flat[x + _DC[k]] < LETHAL):
                    continue
                if g[y] < np.inf:
                    flooding = False  # the search reached a cell that reaches the goal
                    break
                if flooded[y] == 0 and flat[y] < LETHAL:
                    flooded[y] = 1
                    queue[q_tail] = y
                    q_tail += 1

        u = heap[0]
        size -= 1
        if size > 0:
            heap[0] = heap[size]
            pos[heap[0]] = 0
            _sift_down(heap, pos, 0, size, fk, hk, sq)
        state[u] = 2
        expanded += 1

        if u == goal:
            length = 1
            v = u
            while parent[v] >= 0:
                v = parent[v]
                length += 1
            cells = np.empty((length, 2), np.int32)
            v = u
            for i in range(length - 1, -1, -1):
                cells[i, 0] = v // cols - 1
                cells[i, 1] = v % cols - 1
                v = parent[v]
            return True, cells, g[u], expanded

        gu = g[u]
        for k in range(8):
            v = u + offset[k]
            cv = flat[v]
            if not cv < LETHAL or state[v] == 2:
                continue
            if k >= 4 and not (flat[v - _DC[k]] < LETHAL and flat[u + _DC[k]] < LETHAL):
                continue  # no corner cutting: (row of v, col of u) and (row of u, col of v) must be passable
            ng = gu + _STEP[k] * cv
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                if state[v] == 0:
                    vr = v // cols
                    hk[v] = _heuristic(hcode, vr - gr, v - vr * cols - gc)
                fk[v] = _g_prime_jit(ng, alpha) + hk[v]
                seq += 1
                sq[v] = seq
                if state[v] == 0:
                    state[v] = 1
                    heap[size] = v
                    size += 1
                    _sift_up(heap, pos, size - 1, fk, hk, sq)
                else:
                    # Usually f fell and v rises; with alpha = 0 (or tiny) f is unchanged and the later
                    # update ranks v behind its equals, so it may have to sink instead.
                    at = np.int64(pos[v])
                    _sift_up(heap, pos, at, fk, hk, sq)
                    if pos[v] == at:
                        _sift_down(heap, pos, at, size, fk, hk, sq)
    return False, np.empty((0, 2), np.int32), np.inf, expanded


def _prepare(
    cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int], alpha: float, heuristic: str
) -> tuple[np.ndarray, int, int, int, float, int] | None:
    """Validate the arguments and pad the grid with a lethal border, as ``_search`` takes them.

    None where no path can exist: the goal is lethal or either end lies off the grid.
    """
    alpha = float(alpha)
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha!r}")
    if heuristic not in HEURISTICS:
        raise ValueError(f"heuristic must be one of {', '.join(HEURISTICS)}, got {heuristic!r}")
    grid = np.asarray(cost)
    if grid.ndim != 2:
        raise ValueError(f"cost must be a 2-D grid, got shape {grid.shape}")
    if np.any(grid < 1.0):
        raise ValueError(f"cost must be >= 1 everywhere (inf for lethal), got a minimum of {np.nanmin(grid)}")
    rows, cols = grid.shape
    sr, sc = int(start[0]), int(start[1])
    gr, gc = int(goal[0]), int(goal[1])
    if not (0 <= sr < rows and 0 <= sc < cols and 0 <= gr < rows and 0 <= gc < cols):
        return None
    if not grid[gr, gc] < LETHAL:
        return None
    padded = np.full((rows + 2, cols + 2), LETHAL)
    padded[1:-1, 1:-1] = grid
    width = cols + 2
    start_i = (sr + 1) * width + sc + 1
    goal_i = (gr + 1) * width + gc + 1
    return padded.ravel(), width, start_i, goal_i, alpha, HEURISTICS.index(heuristic)


def _path(cells: np.ndarray, cost: float, expanded: int) -> GridPath:
    cells.setflags(write=False)
    return GridPath(cells=cells, cost=float(cost), expanded=int(expanded))


def astar(
    cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int], alpha: float = 0.9, heuristic: str = "octile"
) -> GridPath | None:
    """A path from ``start`` to ``goal`` as (row, col) cells, or None.

    With the octile heuristic it costs at most optimal / alpha (alpha = 1: the
    cheapest; alpha = 0: any path, no bound). None where the goal is lethal,
    unreachable, or either end lies off the grid; ValueError for an alpha
    outside [0, 1], an unknown heuristic, or a cost below 1. ``start == goal``
    gives a one-cell path of cost 0.
    """
    args = _prepare(cost, start, goal, alpha, heuristic)
    if args is None:
        return None
    found, cells, g, expanded = _search(*args)
    return _path(cells, g, expanded) if found else None


def astar_python(
    cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int], alpha: float = 0.9, heuristic: str = "octile"
) -> GridPath | None:
    """``astar`` in pure Python on ``heapq``: the same search, path and expansion count, much slower."""
    args = _prepare(cost, start, goal, alpha, heuristic)
    if args is None:
        return None
    padded, width, start_i, goal_i, alpha, hcode = args
    flat = padded.tolist()
    n = len(flat)
    h_of = octile if hcode == 0 else paper_eq12
    gr, gc = divmod(goal_i, width)
    offsets = [dr * width + dc for dr, dc in zip(_DR, _DC)]
    moves = [(k >= 4, offsets[k], _DC[k], _STEP[k]) for k in range(8)]

    g = [math.inf] * n
    parent = [-1] * n
    h = [0.0] * n
    seq_of = [0] * n
    closed = [False] * n
    sr, sc = divmod(start_i, width)
    g[start_i] = 0.0
    h[start_i] = h_of(sr - gr, sc - gc)
    open_heap = [(g_prime(0.0, alpha) + h[start_i], h[start_i], 0, start_i)]
    seq = 0
    flooded = [False] * n
    flooded[goal_i] = True
    flood: deque[int] = deque([goal_i])
    flooding = start_i != goal_i
    expanded = 0

    while True:
        while open_heap and open_heap[0][2] != seq_of[open_heap[0][3]]:
            heapq.heappop(open_heap)  # stale: the node was updated since, or closed (heapq has no decrease-key)
        if not open_heap:
            return None
        for _ in range(_FLOOD_PER_POP):
            if not flooding:
                break
            if not flood:
                return None
            x = flood.popleft()
            for diagonal, off, dc, _ in moves:
                y = x + off
                if diagonal and not (flat[y - dc] < LETHAL and flat[x + dc] < LETHAL):
                    continue
                if g[y] < math.inf:
                    flooding = False
                    break
                if not flooded[y] and flat[y] < LETHAL:
                    flooded[y] = True
                    flood.append(y)

        u = heapq.heappop(open_heap)[3]
        closed[u] = True
        expanded += 1

        if u == goal_i:
            cells = []
            while u >= 0:
                r, c = divmod(u, width)
                cells.append((r - 1, c - 1))
                u = parent[u]
            return _path(np.array(cells[::-1], dtype=np.int32), g[goal_i], expanded)

        gu = g[u]
        for diagonal, off, dc, step in moves:
            v = u + off
            cv = flat[v]
            if not cv < LETHAL or closed[v]:
                continue
            if diagonal and not (flat[v - dc] < LETHAL and flat[u + dc] < LETHAL):
                continue
            ng = gu + step * cv
            if ng < g[v]:
                if g[v] == math.inf:
                    vr, vc = divmod(v, width)
                    h[v] = h_of(vr - gr, vc - gc)
                g[v] = ng
                parent[v] = u
                seq += 1
                seq_of[v] = seq
                heapq.heappush(open_heap, (g_prime(ng, alpha) + h[v], h[v], seq, v))


def warm() -> float:
    """Compile (or load from numba's cache) the search on a tiny grid; the seconds it took."""
    t0 = time.perf_counter()
    grid = np.ones((3, 3), dtype=np.float32)
    grid[1, 1] = LETHAL
    astar(grid, (0, 0), (2, 2))
    return time.perf_counter() - t0
