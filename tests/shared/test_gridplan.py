"""The grid A* against networkx's Dijkstra on the same directed graph, and paper B's equations by hand."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hallnav.shared import gridplan
from hallnav.shared.gridplan import (
    LETHAL,
    astar,
    astar_python,
    g_prime,
    h_diagonal,
    h_straight,
    octile,
    paper_eq12,
)

SQRT2 = math.sqrt(2.0)
PLANNERS = [astar, astar_python]


def grid(text: str) -> np.ndarray:
    """A cost grid from rows of characters: '.' costs 1, a digit its value, '#' is lethal."""
    rows = [line.strip() for line in text.strip().splitlines()]
    return np.array([[LETHAL if ch == "#" else 1.0 if ch == "." else float(ch) for ch in row] for row in rows])


def reference_graph(cost: np.ndarray, start: tuple[int, int]) -> nx.DiGraph:
    """The moves the planner may make, built from its rules as stated, not from its code."""
    rows, cols = cost.shape
    ok = np.isfinite(cost)
    graph = nx.DiGraph()
    graph.add_node(start)
    for r in range(rows):
        for c in range(cols):
            if not ok[r, c] and (r, c) != start:
                continue  # a lethal cell is never entered, so never left; the start is left even if lethal
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    vr, vc = r + dr, c + dc
                    if (dr, dc) == (0, 0) or not (0 <= vr < rows and 0 <= vc < cols) or not ok[vr, vc]:
                        continue
                    if dr and dc and not (ok[r, vc] and ok[vr, c]):
                        continue  # a diagonal may not cut past a lethal cell
                    graph.add_edge((r, c), (vr, vc), weight=math.hypot(dr, dc) * cost[vr, vc])
    return graph


def optimal(cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> float | None:
    """networkx's cheapest cost, None where there is no path (a lethal goal counts as none)."""
    if not np.isfinite(cost[goal]):
        return None
    graph = reference_graph(cost, start)
    if goal not in graph or not nx.has_path(graph, start, goal):
        return None
    return float(nx.dijkstra_path_length(graph, start, goal))


def assert_valid(path: gridplan.GridPath, cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> None:
    """8-connected, no corner cut, only the start lethal, and the reported cost is the path's own."""
    cells = path.cells
    assert cells.dtype == np.int32 and cells.ndim == 2 and cells.shape[1] == 2
    assert tuple(cells[0]) == start and tuple(cells[-1]) == goal
    assert len({tuple(c) for c in cells}) == len(cells)
    total = 0.0
    for (r0, c0), (r1, c1) in zip(cells[:-1].tolist(), cells[1:].tolist()):
        dr, dc = r1 - r0, c1 - c0
        assert max(abs(dr), abs(dc)) == 1
        assert np.isfinite(cost[r1, c1])
        if dr and dc:
            assert np.isfinite(cost[r0, c1]) and np.isfinite(cost[r1, c0]), "corner cut"
        total += (SQRT2 if dr and dc else 1.0) * float(cost[r1, c1])
    assert path.cost == pytest.approx(total, rel=1e-12, abs=1e-12)


def check_against_networkx(cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> None:
    best = optimal(cost, start, goal)
    for heuristic in ("octile", "paper"):
        for alpha in (1.0, 0.9, 0.5, 0.0):
            fast = astar(cost, start, goal, alpha=alpha, heuristic=heuristic)
            slow = astar_python(cost, start, goal, alpha=alpha, heuristic=heuristic)
            case = f"alpha={alpha} heuristic={heuristic} start={start} goal={goal}\n{cost}"
            assert (fast is None) == (best is None), case
            assert (slow is None) == (best is None), case
            if fast is None or slow is None or best is None:
                continue
            assert_valid(fast, cost, start, goal)
            # The same algorithm: the same path, cost and expansion count, not merely an equal cost.
            assert fast.cost == slow.cost and fast.expanded == slow.expanded, case
            np.testing.assert_array_equal(fast.cells, slow.cells)
            assert fast.cost >= best * (1 - 1e-9), case
            if heuristic == "octile" and alpha == 1.0:
                assert fast.cost == pytest.approx(best, rel=1e-6), case
            elif heuristic == "octile" and alpha > 0:
                assert fast.cost <= best / alpha * (1 + 1e-9), case


# -- paper B's equations --------------------------------------------------------------


@pytest.mark.parametrize(
    "dr, dc, diagonal, straight, eq12, octile_value",
    [
        (3, -5, 3, 8, 1.414 * 3 + 8, 3 * SQRT2 + 2),
        (0, 4, 0, 4, 4.0, 4.0),
        (-2, -2, 2, 4, 2.828 + 4, 2 * SQRT2),
        (0, 0, 0, 0, 0.0, 0.0),
    ],
)
def test_heuristics_by_hand(dr, dc, diagonal, straight, eq12, octile_value):
    assert h_diagonal(dr, dc) == diagonal  # Eq. 10
    assert h_straight(dr, dc) == straight  # Eq. 11
    assert paper_eq12(dr, dc) == pytest.approx(eq12)  # Eq. 12
    assert octile(dr, dc) == pytest.approx(octile_value)


def test_octile_is_the_exact_distance_on_an_all_ones_grid():
    """What makes it admissible for costs >= 1 without scaling; Eq. 12 overestimates off the axes."""
    cost = np.ones((7, 9))
    lengths = nx.single_source_dijkstra_path_length(reference_graph(cost, (3, 4)), (3, 4))
    for (r, c), length in lengths.items():
        assert octile(r - 3, c - 4) == pytest.approx(length)
        assert paper_eq12(r - 3, c - 4) >= length
    assert paper_eq12(3, 3) == pytest.approx(3.414 / SQRT2 * octile(3, 3))


def test_eq9():
    assert g_prime(5.0, 0.9) == pytest.approx(1 + 0.9 * 4)
    assert g_prime(5.0, 1.0) == 5.0
    assert g_prime(5.0, 0.0) == 1.0


# -- against networkx ---------------------------------------------------------------


@st.composite
def grids(draw):
    rows = draw(st.integers(1, 12))
    cols = draw(st.integers(1, 12))
    density = draw(st.floats(0.0, 0.6))
    costs = draw(arrays(np.float64, (rows, cols), elements=st.floats(1.0, 5.0)))
    u = draw(arrays(np.float64, (rows, cols), elements=st.floats(0.0, 1.0, exclude_max=True)))
    cost = np.where(u < density, LETHAL, costs)
    start = (draw(st.integers(0, rows - 1)), draw(st.integers(0, cols - 1)))
    goal = (draw(st.integers(0, rows - 1)), draw(st.integers(0, cols - 1)))
    return cost, start, goal


@settings(max_examples=80, deadline=None, database=None, derandomize=True)
@given(grids())
def test_small_grids_match_networkx(case):
    check_against_networkx(*case)


def test_larger_grids_match_networkx():
    """Obstacle blobs and walls at random densities, on grids where the flood from the goal matters."""
    rng = np.random.default_rng(20240611)
    for _ in range(12):
        rows, cols = rng.integers(20, 41, size=2)
        cost = rng.uniform(1.0, 5.0, size=(rows, cols))
        cost[rng.random((rows, cols)) < rng.uniform(0.0, 0.35)] = LETHAL
        if rng.random() < 0.5:  # a wall across, sometimes with a gap
            c = rng.integers(1, cols - 1)
            cost[:, c] = LETHAL
            if rng.random() < 0.5:
                cost[rng.integers(rows), c] = 1.0
        start = (int(rng.integers(rows)), int(rng.integers(cols)))
        goal = (int(rng.integers(rows)), int(rng.integers(cols)))
        check_against_networkx(cost, start, goal)


def test_an_update_that_keeps_f_reorders_the_open_list():
    """At alpha = 0 a cheaper g leaves f as it was and the later update ranks the cell behind its equals.

    The compiled heap must move such a cell down, not only up, to pop what the reference pops.
    """
    cost = grid("""
        3..333.3
        3##21#.2
        3.3212.2
    """)
    check_against_networkx(cost, (1, 3), (1, 7))


# -- the edges of the contract --------------------------------------------------------


@pytest.mark.parametrize("plan", PLANNERS)
def test_goal_in_a_closed_room_is_unreachable(plan):
    cost = np.ones((40, 40))
    cost[20:31, 20:31] = LETHAL
    cost[22:29, 22:29] = 1.0
    assert plan(cost, (2, 2), (25, 25)) is None
    assert plan(cost, (25, 25), (2, 2)) is None  # and the start shut in
    assert plan(cost, (25, 25), (22, 28)) is not None


@pytest.mark.parametrize("plan", PLANNERS)
def test_lethal_goal_is_none(plan):
    cost = grid("""
        ...
        .#.
        ...
    """)
    assert plan(cost, (0, 0), (1, 1)) is None
    assert plan(cost, (1, 1), (1, 1)) is None  # even where it is the start: no path ends in lethal space


@pytest.mark.parametrize("plan", PLANNERS)
@pytest.mark.parametrize("start, goal", [((-1, 0), (2, 2)), ((0, 3), (2, 2)), ((0, 0), (3, 0)), ((0, 0), (0, -1))])
def test_off_the_grid_is_none(plan, start, goal):
    assert plan(np.ones((3, 3)), start, goal) is None


@pytest.mark.parametrize("plan", PLANNERS)
def test_start_in_lethal_space_leaves_it_without_paying_for_it(plan):
    cost = grid("""
        #23
        ##.
    """)
    path = plan(cost, (0, 0), (0, 2))
    assert path is not None
    assert path.cells.tolist() == [[0, 0], [0, 1], [0, 2]]  # (0,0)->(1,1) would cut past lethal cells
    assert path.cost == 2.0 + 3.0


@pytest.mark.parametrize("plan", PLANNERS)
def test_only_the_start_is_exempt(plan):
    """A start deep in a lethal core, all of its neighbours lethal too, has no way out."""
    cost = grid("""
        #####.
        #####.
        #####.
    """)
    assert plan(cost, (1, 1), (0, 5)) is None
    assert plan(cost, (1, 4), (0, 5)) is not None


@pytest.mark.parametrize("plan", PLANNERS)
def test_no_corner_cutting(plan):
    assert plan(grid(".#\n#."), (0, 0), (1, 1)) is None
    path = plan(grid(".#\n.."), (0, 0), (1, 1))
    assert path is not None and path.cells.tolist() == [[0, 0], [1, 0], [1, 1]] and path.cost == 2.0


@pytest.mark.parametrize("plan", PLANNERS)
def test_start_is_goal(plan):
    path = plan(grid("..\n.."), (1, 0), (1, 0))
    assert path is not None
    assert path.cells.tolist() == [[1, 0]] and path.cost == 0.0


@pytest.mark.parametrize("plan", PLANNERS)
@pytest.mark.parametrize("alpha", [-0.1, 1.5, math.nan])
def test_alpha_outside_zero_one_is_refused(plan, alpha):
    with pytest.raises(ValueError, match=f"alpha must be in \\[0, 1\\], got {alpha!r}"):
        plan(np.ones((3, 3)), (0, 0), (2, 2), alpha=alpha)


@pytest.mark.parametrize("plan", PLANNERS)
def test_bad_arguments_are_refused(plan):
    with pytest.raises(ValueError, match="heuristic must be one of octile, paper, got 'manhattan'"):
        plan(np.ones((3, 3)), (0, 0), (2, 2), heuristic="manhattan")
    with pytest.raises(ValueError, match="cost must be >= 1"):
        plan(np.full((3, 3), 0.5), (0, 0), (2, 2))
    with pytest.raises(ValueError, match="2-D"):
        plan(np.ones(9), (0, 0), (2, 2))


@pytest.mark.parametrize("plan", PLANNERS)
def test_nan_is_lethal(plan):
    cost = np.ones((3, 3))
    cost[:, 1] = math.nan
    assert plan(cost, (0, 0), (0, 2)) is None
    cost[2, 1] = 1.0
    path = plan(cost, (0, 0), (0, 2))
    assert path is not None and [2, 1] in path.cells.tolist()


def test_paper_heuristic_gives_a_valid_but_longer_path():
    """Eq. 12 overestimates, so even at alpha = 1 it can miss the cheapest path."""
    cost = grid("""
        ......
        .33.#3
        3##..#
        ......
        ...#3.
    """)
    start, goal = (0, 0), (4, 5)
    best = optimal(cost, start, goal)
    exact = astar(cost, start, goal, alpha=1.0)
    paper = astar(cost, start, goal, alpha=1.0, heuristic="paper")
    assert exact is not None and paper is not None and best is not None
    assert_valid(paper, cost, start, goal)
    assert exact.cost == pytest.approx(best)
    assert paper.cost > best + 1.0


def test_float32_grid_plans_as_float64_and_path_is_read_only():
    rng = np.random.default_rng(7)
    cost = rng.uniform(1.0, 5.0, size=(30, 30)).astype(np.float32)
    cost[rng.random((30, 30)) < 0.2] = LETHAL
    cost[0, 0] = cost[29, 29] = 1.0
    a = astar(cost, (0, 0), (29, 29))
    b = astar(cost.astype(np.float64), (np.int64(0), np.int64(0)), (29, 29))
    assert a is not None and b is not None
    assert a.cost == b.cost
    np.testing.assert_array_equal(a.cells, b.cells)
    with pytest.raises(ValueError):
        a.cells[0, 0] = 5


def test_warm_compiles_what_the_edge_calls():
    gridplan.warm()
    compiled = len(gridplan._search.signatures)
    assert compiled >= 1
    cost = np.ones((200, 200), dtype=np.float32)
    assert astar(cost, (100, 100), (20, 180)) is not None
    assert astar(cost.astype(np.float64), (100, 100), (20, 180), alpha=1.0, heuristic="paper") is not None
    assert len(gridplan._search.signatures) == compiled  # no compile left for the first frame


def test_uncacheable_function_still_compiles():
    """Where numba finds no cache directory it raises at decoration; _jit compiles without the cache then."""
    namespace: dict = {}
    exec(compile("def double(x):\n    return 2 * x\n", "<generated>", "exec"), namespace)
    with pytest.raises(RuntimeError, match="cannot cache"):
        gridplan.numba.njit(cache=True)(namespace["double"])
    assert gridplan._jit(namespace["double"])(21) == 42
