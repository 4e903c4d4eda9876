"""From low-quality regions to an ordered, safe, budgeted capture route.

* **Selection**: the budget's poses are shared among the regions in proportion to their size
  (every region gets one, worst regions first when there are more regions than poses); inside
  a region the lowest-probability candidates are taken first, each at least ``min_spacing_m``
  from the others (halved until the share fits), so the views go where the evaluator is most
  worried without piling onto one spot.
  ``within="hybrid"`` takes ``round(share x max_poses)`` poses as 'worst' does and the rest by
  plain farthest point over the ``allowed`` candidates, from the cameras and the poses already
  chosen: the worst of the low regions are seen to, and the rest of the budget goes where no
  camera has been yet (the held-out views that stay worst after a 'worst' plan are often
  outside the region it filled).
* **Legs**: a leg is flown straight when it stays inside the geofence with ``margin_m`` of the
  NeRF's free space; otherwise over the top (climb to ``transit_alt_m``, cross, descend) when
  that is clear; otherwise along the shortest path through the occupancy map's free cells
  (those with ``margin_m`` of clearance inside the geofence, 6-connected), cut down to the
  fewest straight, clear pieces. The turning points are sent as non-capturing waypoints. A
  leg is not flyable only when its ends lie in different pockets of free space. (Before the
  search, a capture under an overhang of the NeRF's density had no leg out but the one it
  came in by, and the route stopped there: one courtyard plan lost 7 of its 16 poses.)
* **Order**: nearest neighbour from the drone's position, then 2-opt over the open path
  (``order="2opt"``); ``order="subsequent"`` keeps the candidates' own order (the paper's
  ordering, kept to compare against).
* **Budget**: at most ``max_poses`` captures, ``max_path_m`` of path, and the battery the route
  costs (:class:`~flynerf.shared.energy.EnergyModel`: its flight time — path / speed, dwell per
  capture, climb and descent — and its path) within the charge left above the reserve, from
  the drone's telemetry; over budget, the highest-probability poses are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse.csgraph import dijkstra

from flynerf.shared.energy import EnergyModel, plan_cost
from flynerf.shared.messages import CapturePose

from .occupancy import OccupancyMap

__all__ = ["Budget", "LegChecker", "Route", "WITHIN", "farthest_point", "select_poses", "plan_route"]

WITHIN = ("worst", "hybrid")  #: the ways :func:`select_poses` picks


@dataclass(frozen=True)
class Budget:
    max_poses: int = 16
    max_path_m: float = 600.0
    speed_mps: float = 3.0
    dwell_s: float = 2.0
    energy: EnergyModel = EnergyModel()
    battery_pct: float = 100.0  #: the drone's charge when the route is planned (its telemetry)
    airborne: bool = False  #: it hovers already: no take-off to pay for
    climb_mps: float = 2.0

    def fits(self, path_m: float, flight_s: float) -> bool:
        """Whether a route fits the battery, 1% short of the drone's own limit (the two estimate
        the same plan from starts that may differ by their minimum altitudes)."""
        return self.energy.pct(flight_s, path_m) <= self.energy.available_pct(self.battery_pct) - 1.0


@dataclass
class LegChecker:
    occupancy: OccupancyMap | None
    geofence: np.ndarray  #: (2, 3) world lo, hi
    margin_m: float = 1.5
    transit_alt_m: float | None = None

    def inside(self, p) -> bool:
        p = np.asarray(p, float)
        return bool(np.all(p >= self.geofence[0]) and np.all(p <= self.geofence[1]))

    def straight(self, a, b) -> bool:
        if not (self.inside(a) and self.inside(b)):
            return False
        return self.occupancy is None or self.occupancy.segment_free(a, b, self.margin_m)

    def path(self, a, b) -> list[np.ndarray] | None:
        """Waypoints after ``a`` up to and including ``b`` of a flyable leg, or None."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        if self.straight(a, b):
            return [b]
        z = self.transit_alt_m if self.transit_alt_m is not None else self.geofence[1][2] - self.margin_m
        up, over = np.array([a[0], a[1], z]), np.array([b[0], b[1], z])
        if self.straight(a, up) and self.straight(up, over) and self.straight(over, b):
            return [up, over, b]
        return self._search(a, b)

    def reachable(self, a, points) -> np.ndarray:
        """Whether each of ``points`` (N, 3) lies in the same pocket of free space as ``a``
        (so that some leg joins them)."""
        pts = np.asarray(points, float).reshape(-1, 3)
        if self.occupancy is None:
            return np.array([self.inside(a) and self.inside(p) for p in pts], bool)
        la = self._label_at(a)
        return np.array([la > 0 and self._label_at(p) == la for p in pts], bool)

    # -- the search through the free cells

    def _free_space(self):
        """(labels, node, graph, cells, trees), built once: the free cells' 6-connected pockets
        (0 = not free), each free cell's node number (-1 = none), the graph of unit moves
        between them (metres), each node's cell, and the shortest-path trees found so far."""
        if getattr(self, "_free", None) is None:
            occ = self.occupancy
            shape = occ.occupied.shape
            centres = [occ.lo[i] + np.arange(shape[i]) * occ.cell_m for i in range(3)]
            inside = [(c >= self.geofence[0][i]) & (c <= self.geofence[1][i]) for i, c in enumerate(centres)]
            free = (occ.clearance_m >= self.margin_m) & inside[0][:, None, None] & inside[1][None, :, None] & inside[2][None, None, :]
            labels, _ = ndimage.label(free)
            node = np.full(shape, -1, np.int64)
            node[free] = np.arange(int(free.sum()))
            rows, cols = [], []
            for ax in range(3):
                a = [slice(None)] * 3
                b = [slice(None)] * 3
                a[ax], b[ax] = slice(0, -1), slice(1, None)
                both = free[tuple(a)] & free[tuple(b)]
                rows.append(node[tuple(a)][both])
                cols.append(node[tuple(b)][both])
            r, c = np.concatenate(rows), np.concatenate(cols)
            n = int(free.sum())
            graph = sparse.coo_matrix((np.full(len(r), occ.cell_m), (r, c)), shape=(n, n)).tocsr()
            # node numbers follow C order, as argwhere does: row k is node k's cell
            self._free = (labels, node, graph, np.argwhere(free), {})
        return self._free

    def _cell(self, p) -> tuple[int, int, int] | None:
        idx, inside = self.occupancy.cells(p)
        return tuple(int(i) for i in idx[0]) if inside[0] else None

    def _label_at(self, p) -> int:
        c = self._cell(p)
        return 0 if c is None else int(self._free_space()[0][c])

    def _search(self, a, b) -> list[np.ndarray] | None:
        if self.occupancy is None or not (self.inside(a) and self.inside(b)):
            return None
        labels, node, graph, node_cell, trees = self._free_space()
        ca, cb = self._cell(a), self._cell(b)
        if ca is None or cb is None or labels[ca] == 0 or labels[ca] != labels[cb]:
            return None
        src, dst = int(node[ca]), int(node[cb])
        if src not in trees:
            trees[src] = dijkstra(graph, directed=False, indices=src, return_predecessors=True)[1]
        pred = trees[src]
        cells = [dst]
        while cells[-1] != src:
            cells.append(int(pred[cells[-1]]))
        occ = self.occupancy
        pts = [a] + [occ.lo + node_cell[k] * occ.cell_m for k in cells[::-1][1:-1]] + [b]
        out, i = [], 0
        while i < len(pts) - 1:  # the farthest point still in straight, clear sight
            j = next((j for j in range(len(pts) - 1, i, -1) if self.straight(pts[i], pts[j])), None)
            if j is None:
                return None
            out.append(np.asarray(pts[j], float))
            i = j
        return out

    def cost(self, a, b) -> float:
        p = self.path(a, b)
        if p is None:
            return np.inf
        pts = [np.asarray(a, float)] + p
        return float(sum(np.linalg.norm(pts[i + 1] - pts[i]) for i in range(len(pts) - 1)))


@dataclass
class Route:
    poses: list[CapturePose]  #: the plan, transit waypoints included (capture=False)
    captures: list[int]  #: candidate indices captured, in flight order
    path_m: float
    flight_s: float
    dropped: dict = field(default_factory=dict)  #: reason -> count


def _spread_worst(members, probs, positions, k: int, min_spacing_m: float) -> list[int]:
    """``k`` of ``members``: the lowest-probability first, each at least ``min_spacing_m``
    from those already chosen (the spacing halves until ``k`` fit)."""
    order = [int(i) for i in members[np.argsort(probs[members], kind="stable")]]
    spacing = min_spacing_m
    while True:
        chosen = []
        for i in order:
            if all(np.linalg.norm(positions[i] - positions[j]) >= spacing for j in chosen):
                chosen.append(i)
                if len(chosen) == k:
                    return chosen
        if spacing < 1e-3:
            return chosen
        spacing /= 2


def farthest_point(positions: np.ndarray, k: int, cameras=None, weights=None) -> list[int]:
    """``k`` indices into ``positions`` (N, 3) by (weighted) farthest point: each next one
    maximises ``weight x distance to the nearest of cameras (M, 3) and those already chosen``
    (weight 1 where ``weights`` is None; with no cameras the first is the highest-weighted)."""
    pts = np.asarray(positions, float).reshape(-1, 3)
    cams = np.asarray(cameras if cameras is not None else [], float).reshape(-1, 3)
    w = np.ones(len(pts)) if weights is None else np.asarray(weights, float)
    d = np.min(np.linalg.norm(pts[:, None] - cams[None], axis=2), axis=1) if len(cams) else np.full(len(pts), np.inf)
    free = np.ones(len(pts), bool)
    chosen = []
    for _ in range(min(k, len(pts))):
        score = w * d if chosen or len(cams) else w
        j = int(np.argmax(np.where(free, score, -np.inf)))
        chosen.append(j)
        free[j] = False
        d = np.minimum(d, np.linalg.norm(pts - pts[j], axis=1))
    return chosen


def select_poses(probs: np.ndarray, region_of: np.ndarray, positions: np.ndarray, max_poses: int,
                 min_spacing_m: float = 6.0, within: str = "worst", cameras=None, share: float = 0.75,
                 allowed=None) -> list[int]:
    """Candidate indices to capture. ``region_of``: region label per candidate (0 = not low);
    ``within``: ``"worst"`` (each region's share, lowest probability first, spaced
    ``min_spacing_m``) or ``"hybrid"``: ``share`` of the budget as 'worst', the rest by farthest
    point over the candidates ``allowed`` (a mask; default all) from ``cameras`` (the positions
    already captured from) and the poses already chosen (see the module docstring)."""
    if within not in WITHIN:
        raise ValueError(f"within must be one of {', '.join(map(repr, WITHIN))}, got {within!r}")
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"share must lie in [0, 1], got {share}")
    cams = np.asarray(cameras if cameras is not None else [], float).reshape(-1, 3)
    regions = [r for r in np.unique(region_of) if r > 0]
    if not regions or max_poses <= 0:
        return []
    if within == "hybrid":
        out = select_poses(probs, region_of, positions, int(round(share * max_poses)), min_spacing_m, "worst")
        pos = np.asarray(positions, float).reshape(-1, 3)
        ok = np.ones(len(pos), bool) if allowed is None else np.asarray(allowed, bool).copy()
        if ok.shape != (len(pos),):
            raise ValueError(f"allowed must be one flag per candidate ({len(pos)}), got shape {ok.shape}")
        ok[out] = False
        pool = np.flatnonzero(ok)
        taken = np.concatenate([pos[out].reshape(-1, 3), cams])
        return out + [int(pool[j]) for j in farthest_point(pos[pool], max_poses - len(out), taken)]
    members = {r: np.where(region_of == r)[0] for r in regions}
    # worst first: lowest mean probability
    regions.sort(key=lambda r: float(np.mean(probs[members[r]])))
    total = sum(len(m) for m in members.values())
    shares = {r: 0 for r in regions}
    for r in regions[:max_poses]:
        shares[r] = 1
    left = max_poses - sum(shares.values())
    while left > 0:
        # give the next pose to the region with the most members per pose so far
        r = max(regions, key=lambda r: (len(members[r]) / (shares[r] + 1)) if shares[r] < len(members[r]) else -1)
        if shares[r] >= len(members[r]):
            break
        shares[r] += 1
        left -= 1
    out = []
    for r in regions:
        if shares[r]:
            out += _spread_worst(members[r], probs, positions, shares[r], min_spacing_m)
    assert len(out) <= max_poses and total >= len(out)
    return out


def _nearest_neighbour(start, pts, cost) -> list[int]:
    left, order, cur = list(range(len(pts))), [], start
    while left:
        c = [cost(cur, pts[j]) for j in left]
        k = int(np.argmin(c))
        if not np.isfinite(c[k]):
            break  # the rest cannot be reached
        order.append(left.pop(k))
        cur = pts[order[-1]]
    return order


def _two_opt(start, pts, order, cost) -> list[int]:
    nodes = [start] + [pts[i] for i in order]
    n = len(nodes)
    c = {}

    def cc(i, j):
        if (i, j) not in c:
            c[(i, j)] = c[(j, i)] = cost(nodes[i], nodes[j])
        return c[(i, j)]

    seq = list(range(n))
    improved = True
    while improved:
        improved = False
        for i in range(1, n - 1):
            for j in range(i + 1, n):
                a, b = seq[i - 1], seq[i]
                d = seq[j]
                e = seq[j + 1] if j + 1 < n else None
                before = cc(a, b) + (cc(d, e) if e is not None else 0.0)
                after = cc(a, d) + (cc(b, e) if e is not None else 0.0)
                if after < before - 1e-9:
                    seq[i : j + 1] = seq[i : j + 1][::-1]
                    improved = True
    return [order[k - 1] for k in seq[1:]]


def _build(start, poses: list[CapturePose], order: list[int], legs: LegChecker, budget: Budget):
    out, cur = [], np.asarray(start, float)
    for i in order:
        p = np.asarray(poses[i].position_m, float)
        wps = legs.path(cur, p)
        for w in wps[:-1]:
            out.append(CapturePose(tuple(float(x) for x in w), poses[i].yaw_deg, 0.0, capture=False))
        out.append(poses[i])
        cur = p
    path, flight_s = plan_cost(start, [p.position_m for p in out], len(order), budget.speed_mps, budget.dwell_s,
                               budget.climb_mps, budget.airborne)  # the drone checks the plan it is sent with the same sum
    return out, path, flight_s


def plan_route(start, poses: list[CapturePose], probs: np.ndarray, legs: LegChecker, budget: Budget = Budget(),
               order: str = "2opt") -> Route:
    """Order ``poses`` (the selected candidates, with their probabilities) into a route from
    ``start`` (the drone's position, at take-off altitude if it is on the ground)."""
    if order not in ("2opt", "subsequent"):
        raise ValueError(f"order must be '2opt' or 'subsequent', got {order!r}")
    pts = [np.asarray(p.position_m, float) for p in poses]
    start = np.asarray(start, float)
    dropped = {}
    keep = [i for i in range(len(poses)) if legs.inside(pts[i])]
    if len(keep) < len(poses):
        dropped["outside the geofence"] = len(poses) - len(keep)
    keep = sorted(keep, key=lambda i: probs[i])[: budget.max_poses]
    if len(poses) - dropped.get("outside the geofence", 0) > len(keep):
        dropped["over max_poses"] = len(poses) - dropped.get("outside the geofence", 0) - len(keep)
    while True:
        sub = [pts[i] for i in keep]
        if order == "subsequent":
            seq, cur = [], start
            for k in sorted(range(len(keep)), key=lambda k: keep[k]):
                if np.isfinite(legs.cost(cur, sub[k])):
                    seq.append(k)
                    cur = sub[k]
        else:
            seq = _nearest_neighbour(start, sub, legs.cost)
            seq = _two_opt(start, sub, seq, legs.cost) if len(seq) > 2 else seq
        if len(seq) < len(keep):
            dropped["no clear leg"] = dropped.get("no clear leg", 0) + len(keep) - len(seq)
        chosen = [keep[k] for k in seq]
        plan, path, flight_s = _build(start, poses, chosen, legs, budget)
        if not chosen or (path <= budget.max_path_m and budget.fits(path, flight_s)):
            return Route(plan, chosen, path, flight_s, dropped)
        worst = max(chosen, key=lambda i: probs[i])  # drop the best-quality pose first
        keep = [i for i in chosen if i != worst]
        dropped["over the path/battery budget"] = dropped.get("over the path/battery budget", 0) + 1
