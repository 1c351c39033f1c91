"""Numba kernels: feasibility, stability scores, scans. The hot path of every decision.

All kernels are `njit(cache=True, nogil=True)`: compiled once (cached on disk), and they release
the GIL so the service can run decisions in worker threads. Heightmaps are int32 arrays of shape
(L, W) indexed [x, y]; a shipment's containers are stacked as `heights[c]`, shape (C, L, W).
Orientation extents come as int64 arrays of shape (n, 3): dx, dy, dz.

Candidate order. Ranked candidates are kept best first by the key (-score, c, x, y, o): on equal
scores the earlier container, then lower x, then lower y, then the earlier orientation wins, so
every decision is deterministic. With `in_order` the key is (c, -score, x, y, o): any candidate in
an earlier container outranks every candidate in a later one (containers are filled in order).
"""

from __future__ import annotations

import numpy as np
from numba import njit

NONE = 0
CORNERS = 1
FULL = 2

MODE_FIRST = 0
MODE_LOWEST = 1
MODE_HIGHEST = 2
MODE_DBL = 3
MODE_HM = 4

SEEN_EMPTY = 1
"""rank_points / rank_cells `seen`: the container was searched and holds no feasible anchor."""
SEEN_FIT = 2
"""rank_points / rank_cells `seen`: the container holds a feasible anchor."""

SCORE_STABILITY = 0
"""Scorer code: the seed's S in its literal units (cells); weights are the five alphas."""
SCORE_FEATURES = 1
"""Scorer code: a weighted sum of the scale-free FEATURES; weights has N_FEATURES entries."""

FEATURES = (
    "g_var",  # sum over the ring of |h - top| / (ring cells x H): the seed's G_var, scale-free
    "g_high",  # ring cells above the box's top / ring cells
    "g_flush",  # ring cells level with the box's top / ring cells
    "ij",  # (c * L + x + y) / (L + W): the seed's i + j, one container length per container
    "z",  # resting level / H
    "top",  # (z + dz) / H
    "x",  # x / L
    "y",  # y / W
    "void",  # volume trapped under the box / (dx * dy * H)
    "contact",  # side area touching a wall or a neighbour column / (2 (dx + dy) dz)
    "support",  # footprint cells at level z / (dx * dy): the share of the bottom that rests on something
    "dz",  # the box's height as placed / H
    "upright",  # (dz - shortest side) / (longest - shortest side): 0 lying flat, 1 on its end (0 for a cube)
    "across",  # dy / (dx + dy): the share of the footprint's sides that runs along the container's width
)
"""The scale-free terms a SCORE_FEATURES score weighs, in weight order. Each is a ratio of like
quantities, so one weight vector means the same on a 10 x 10 bin and a 587 x 233 truck."""
N_FEATURES = len(FEATURES)


@njit(cache=True, nogil=True)
def rest_level(hm: np.ndarray, x: int, y: int, dx: int, dy: int, dz: int, height: int, support: int) -> int:
    """Level z at which a (dx, dy, dz) box rests with its minimum corner at (x, y); -1 if infeasible."""
    length, width = hm.shape
    if x < 0 or y < 0 or x + dx > length or y + dy > width:
        return -1
    x1 = x + dx - 1
    y1 = y + dy - 1
    if support == CORNERS:
        z = hm[x, y]
        # the height test first: in a nearly full container it refuses most anchors with one read
        if z + dz > height or hm[x1, y1] != z or hm[x1, y] != z or hm[x, y1] != z:
            return -1
        for i in range(x, x1 + 1):
            for j in range(y, y1 + 1):
                if hm[i, j] > z:
                    return -1
        return z
    if support == FULL:
        z = hm[x, y]
        if z + dz > height:
            return -1
        for i in range(x, x1 + 1):
            for j in range(y, y1 + 1):
                if hm[i, j] != z:
                    return -1
        return z
    z = 0
    for i in range(x, x1 + 1):
        for j in range(y, y1 + 1):
            if hm[i, j] > z:
                z = hm[i, j]
    if z + dz > height:
        return -1
    return z


@njit(cache=True, nogil=True)
def ring_terms(hm: np.ndarray, x: int, y: int, dx: int, dy: int, z: int, top: int) -> tuple[int, int, int, int, int]:
    """(ring cells, G_var, G_high, G_flush, side contact) over the ring of cells bordering the footprint.

    The ring is the cells sharing an edge with the footprint (the four side strips, no diagonal
    corner cells), inside the container: walls contribute no ring cell. `z` is the box's resting
    level and `top` = z + dz the level of its top surface after placing. Side contact is the side
    area touching something: a wall's whole strip (its length x dz), and for each ring cell above z
    the part of it up to the top.
    """
    length, width = hm.shape
    ring = 0
    g_var = 0
    g_high = 0
    g_flush = 0
    contact = 0
    for side in range(4):
        if side == 0:
            at_wall = x == 0
            i0, i1, j0, j1 = x - 1, x, y, y + dy
        elif side == 1:
            at_wall = x + dx >= length
            i0, i1, j0, j1 = x + dx, x + dx + 1, y, y + dy
        elif side == 2:
            at_wall = y == 0
            i0, i1, j0, j1 = x, x + dx, y - 1, y
        else:
            at_wall = y + dy >= width
            i0, i1, j0, j1 = x, x + dx, y + dy, y + dy + 1
        if at_wall:
            contact += ((i1 - i0) * (j1 - j0)) * (top - z)
            continue
        for i in range(i0, i1):
            for j in range(j0, j1):
                h = hm[i, j]
                ring += 1
                if h > top:
                    g_high += 1
                    g_var += h - top
                elif h == top:
                    g_flush += 1
                else:
                    g_var += top - h
                if h > z:
                    contact += min(h, top) - z
    return ring, g_var, g_high, g_flush, contact


@njit(cache=True, nogil=True)
def score_terms(hm: np.ndarray, x: int, y: int, dx: int, dy: int, top: int) -> tuple[int, int, int]:
    """(G_var, G_high, G_flush) over the ring of cells bordering the footprint (ring_terms); `top`
    is z + dz, the level of the box's top surface after placing."""
    _, g_var, g_high, g_flush, _ = ring_terms(hm, x, y, dx, dy, top, top)
    return g_var, g_high, g_flush


@njit(cache=True, nogil=True)
def stability_score(
    hm: np.ndarray, c: int, x: int, y: int, z: int, dx: int, dy: int, dz: int, alphas: np.ndarray
) -> float:
    """The seed's S = -a1*G_var + a2*G_high + a3*G_flush - a4*(i+j) - a5*h.

    i + j is measured on the containers lined up along x (container c starts at x = c * L), so
    earlier containers and the corner at the origin are preferred; h is the resting level z.
    """
    g_var, g_high, g_flush = score_terms(hm, x, y, dx, dy, z + dz)
    ij = c * hm.shape[0] + x + y
    return -alphas[0] * g_var + alphas[1] * g_high + alphas[2] * g_flush - alphas[3] * ij - alphas[4] * z


@njit(cache=True, nogil=True)
def placement_features(
    hm: np.ndarray, c: int, x: int, y: int, z: int, dx: int, dy: int, dz: int, height: int, out: np.ndarray
) -> None:
    """The FEATURES of a feasible placement (resting at z) into out[:N_FEATURES]."""
    below, at_z = footprint_sums(hm, x, y, dx, dy, z)
    features_from(hm, c, x, y, z, dx, dy, dz, height, below, at_z, out)


@njit(cache=True, nogil=True)
def footprint_sums(hm: np.ndarray, x: int, y: int, dx: int, dy: int, z: int) -> tuple[int, int]:
    """(sum of the heights under the footprint, cells of it at level z): the void and support terms'."""
    below = 0
    at_z = 0
    for i in range(x, x + dx):
        for j in range(y, y + dy):
            v = hm[i, j]
            below += v
            if v == z:
                at_z += 1
    return below, at_z


@njit(cache=True, nogil=True)
def features_from(
    hm: np.ndarray, c: int, x: int, y: int, z: int, dx: int, dy: int, dz: int, height: int, below: int, at_z: int,
    out: np.ndarray,
) -> None:
    """placement_features given the footprint's sums (footprint_sums, or rank_cells' window maps)."""
    length, width = hm.shape
    top = z + dz
    ring, g_var, g_high, g_flush, contact = ring_terms(hm, x, y, dx, dy, z, top)
    area = dx * dy
    if ring > 0:
        out[0] = g_var / (ring * height)
        out[1] = g_high / ring
        out[2] = g_flush / ring
    else:
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0
    out[3] = (c * length + x + y) / (length + width)
    out[4] = z / height
    out[5] = top / height
    out[6] = x / length
    out[7] = y / width
    out[8] = (area * z - below) / (area * height)
    out[9] = contact / (2 * (dx + dy) * dz)
    out[10] = at_z / area
    out[11] = dz / height
    shortest = min(dx, dy, dz)
    longest = max(dx, dy, dz)
    out[12] = (dz - shortest) / (longest - shortest) if longest > shortest else 0.0
    out[13] = dy / (dx + dy)


@njit(cache=True, nogil=True)
def candidate_score(
    hm: np.ndarray,
    c: int,
    x: int,
    y: int,
    z: int,
    dx: int,
    dy: int,
    dz: int,
    height: int,
    scorer: int,
    weights: np.ndarray,
    scratch: np.ndarray,
) -> float:
    """The score a ranking maximises: the seed's S (SCORE_STABILITY) or weights . FEATURES."""
    if scorer == SCORE_STABILITY:
        return stability_score(hm, c, x, y, z, dx, dy, dz, weights)
    placement_features(hm, c, x, y, z, dx, dy, dz, height, scratch)
    return _weighed(weights, scratch)


@njit(cache=True, nogil=True)
def _weighed(weights: np.ndarray, features: np.ndarray) -> float:
    s = 0.0
    for f in range(N_FEATURES):
        s += weights[f] * features[f]
    return s


@njit(cache=True, nogil=True)
def max_counts(hm: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """How many cells of each dx x dy window hold the window's highest level: int32 (L-dx+1, W-dy+1).
    A box rests on the highest cell under it (every support rule), so at a feasible anchor this is
    footprint_sums' at_z. Along y, each row's window maximum and its count; then along x, the maximum
    of those and the sum of the counts that reach it."""
    length, width = hm.shape
    nx = length - dx + 1
    ny = width - dy + 1
    row_max = np.empty((length, ny), dtype=np.int32)
    row_n = np.empty((length, ny), dtype=np.int32)
    for i in range(length):
        for j in range(ny):
            m = hm[i, j]
            n = 1
            for t in range(j + 1, j + dy):
                v = hm[i, t]
                if v > m:
                    m = v
                    n = 1
                elif v == m:
                    n += 1
            row_max[i, j] = m
            row_n[i, j] = n
    out = np.empty((nx, ny), dtype=np.int32)
    for x in range(nx):
        for j in range(ny):
            m = row_max[x, j]
            n = row_n[x, j]
            for i in range(x + 1, x + dx):
                v = row_max[i, j]
                if v > m:
                    m = v
                    n = row_n[i, j]
                elif v == m:
                    n += row_n[i, j]
            out[x, j] = n
    return out


LOAD_TOLERANCE = 1e-6
"""kg: a load or payload may exceed its limit by this much (float sums of shares are not exact)."""


@njit(cache=True, nogil=True)
def _spread(limits: tuple, c: int, x: int, y: int, dx: int, dy: int, z: int, hm: np.ndarray, commit: bool) -> bool:
    """The load-bearing rule of `admissible` (see there); `commit` also takes what each box receives off
    its spare capacity (the placement is being applied: the caller checked it first)."""
    weight, _room, bearing, owners, sup_ptr, sup_idx, sup_frac, spare, delta = limits
    if not bearing or weight <= 0.0 or z == 0:
        return True
    own = owners[c]
    contact = 0
    for i in range(x, x + dx):
        for j in range(y, y + dy):
            if hm[i, j] == z and own[i, j] >= 0:
                contact += 1
    if contact == 0:
        return True
    share = weight / contact
    hi = -1
    lo = delta.shape[0]
    for i in range(x, x + dx):
        for j in range(y, y + dy):
            if hm[i, j] == z:
                b = own[i, j]
                if b >= 0:
                    delta[b] += share
                    hi = max(hi, b)
                    lo = min(lo, b)
    ok = True
    # what rests on a box was placed after it (a box rests on what is under it): one sweep downwards
    # by placement index reaches every box below after all its loads from above are summed
    b = hi
    while b >= lo:
        d = delta[b]
        if d != 0.0:
            if not commit and d > spare[b] + LOAD_TOLERANCE:
                ok = False
                break
            if commit:
                spare[b] -= d
            for s in range(sup_ptr[b], sup_ptr[b + 1]):
                t = sup_idx[s]
                delta[t] += d * sup_frac[s]
                lo = min(lo, t)
        b -= 1
    for t in range(lo, hi + 1):
        delta[t] = 0.0
    return ok


@njit(cache=True, nogil=True)
def has_room(limits: tuple, c: int) -> bool:
    """The payload part of `admissible`: whether container c takes the box's weight at all."""
    return limits[0] <= limits[1][c] + LOAD_TOLERANCE


@njit(cache=True, nogil=True)
def bears(limits: tuple) -> bool:
    """Whether the load-bearing part of `admissible` can refuse anything (a weight, loads tracked)."""
    return limits[2] and limits[0] > 0.0


@njit(cache=True, nogil=True)
def admissible(limits: tuple, c: int, x: int, y: int, dx: int, dy: int, z: int, hm: np.ndarray) -> bool:
    """Whether a geometrically feasible placement (resting at z in container c) keeps the weight rules.

    `limits` is ShipmentState.limits(box): (weight, room, bearing, owners, sup_ptr, sup_idx, sup_frac,
    spare, delta).
    - payload: weight <= room[c] (the container's payload minus what it holds) + LOAD_TOLERANCE;
    - load bearing (when `bearing`): the box's weight is split among the boxes its bottom touches (the
      footprint cells at level z; owners[c] says whose top each cell is, -1 the floor) in proportion to
      the contact cells, and each of those passes what it receives on to the boxes under it in the
      proportions of its own contact (sup_ptr / sup_idx / sup_frac: CSR rows by placement index). No
      box may receive more than its spare capacity (max_load minus its load) + LOAD_TOLERANCE.
    `delta` is scratch of one float per placement, all zero, and is left all zero.
    """
    return has_room(limits, c) and _spread(limits, c, x, y, dx, dy, z, hm, False)


@njit(cache=True, nogil=True)
def carry(limits: tuple, c: int, x: int, y: int, dx: int, dy: int, z: int, hm: np.ndarray) -> None:
    """Apply an admissible placement's weight to the boxes under it (their spare capacity shrinks)."""
    _spread(limits, c, x, y, dx, dy, z, hm, True)


@njit(cache=True, nogil=True)
def _push_topk(
    k: int,
    n: int,
    s: float,
    c: int,
    x: int,
    y: int,
    z: int,
    o: int,
    out_s: np.ndarray,
    out_i: np.ndarray,
    in_order: bool,
) -> int:
    """Insert a candidate into the best-first top-k arrays, skipping exact duplicates; returns new n.

    out_i rows are (c, x, y, z, o).
    """
    pos = _slot(k, n, s, c, x, y, o, out_s, out_i, in_order)
    if pos >= k:
        return n
    last = n if n < k else k - 1
    for t in range(last, pos, -1):
        out_s[t] = out_s[t - 1]
        for q in range(5):
            out_i[t, q] = out_i[t - 1, q]
    out_s[pos] = s
    out_i[pos, 0] = c
    out_i[pos, 1] = x
    out_i[pos, 2] = y
    out_i[pos, 3] = z
    out_i[pos, 4] = o
    return n + 1 if n < k else k


@njit(cache=True, nogil=True)
def _slot(
    k: int, n: int, s: float, c: int, x: int, y: int, o: int, out_s: np.ndarray, out_i: np.ndarray, in_order: bool
) -> int:
    """Where _push_topk would insert the candidate: its index in the top-k, or k when it would not enter
    (ranked below the k held, or already present)."""
    # find insertion slot by key (-s, c, x, y, o)
    pos = n
    for t in range(n):
        if out_i[t, 0] == c and out_i[t, 1] == x and out_i[t, 2] == y and out_i[t, 4] == o:
            return k  # already present (reached from another search point)
    for t in range(n):
        ts = out_s[t]
        if in_order and c != out_i[t, 0]:
            if c < out_i[t, 0]:
                pos = t
                break
            continue
        if s > ts:
            pos = t
            break
        if s == ts:
            tc, tx, ty, to = out_i[t, 0], out_i[t, 1], out_i[t, 2], out_i[t, 4]
            if (c, x, y, o) < (tc, tx, ty, to):
                pos = t
                break
    return min(pos, k)


@njit(cache=True, nogil=True)
def rank_points(
    heights: np.ndarray,
    height: int,
    points: np.ndarray,
    n_points: int,
    ext: np.ndarray,
    support: int,
    scorer: int,
    weights: np.ndarray,
    in_order: bool,
    k: int,
    enough: int,
    out_s: np.ndarray,
    out_i: np.ndarray,
    limits: tuple,
    skip: np.ndarray,
    seen: np.ndarray,
) -> int:
    """Ranking over the seed's search space: every point (c, px, py) and orientation, at the anchors
    (px + sx*dx, py + sy*dy) for sx, sy in {-1, 0, 1}. Fills the top-k; returns how many.

    skip, seen: uint8 per container. A container with skip[c] set is not searched (known to hold no
    feasible anchor for these extents: ShipmentState.unfit_skip). seen[c] is set to SEEN_EMPTY when
    every point of container c was searched without a feasible anchor, SEEN_FIT when one was found
    (whether or not it entered the top-k); it is left as it was for a container not searched.

    `points` rows are grouped by ascending container (update_points keeps them so). In "in_order"
    mode candidates from earlier containers cannot be displaced by a later one's, so the scan stops at
    the first container boundary once `enough` are held: k for an exact top-k; fewer where the caller
    uses only the first `enough` of a re-ordering that keeps containers in order.
    """
    n = 0
    prev_c = -1
    scratch = np.empty(N_FEATURES, dtype=np.float64)
    weighed = bears(limits)
    passing = False
    for p in range(n_points):
        c = points[p, 0]
        if c != prev_c:
            if in_order and n >= enough:
                break
            prev_c = c
            passing = skip[c] != 0 or not has_room(limits, c)
            if not passing and seen[c] == 0:
                seen[c] = SEEN_EMPTY
        if passing:
            continue
        px = points[p, 1]
        py = points[p, 2]
        hm = heights[c]
        length, width = hm.shape
        for o in range(ext.shape[0]):
            dx = ext[o, 0]
            dy = ext[o, 1]
            dz = ext[o, 2]
            for sx in range(-1, 2):
                x = px + sx * dx
                if x < 0 or x + dx > length:  # outside on x for every sy: most anchors near a wall end here
                    continue
                for sy in range(-1, 2):
                    y = py + sy * dy
                    if y < 0 or y + dy > width:
                        continue
                    z = rest_level(hm, x, y, dx, dy, dz, height, support)
                    if z < 0 or (weighed and not _spread(limits, c, x, y, dx, dy, z, hm, False)):
                        continue
                    seen[c] = SEEN_FIT
                    s = candidate_score(hm, c, x, y, z, dx, dy, dz, height, scorer, weights, scratch)
                    n = _push_topk(k, n, s, c, x, y, z, o, out_s, out_i, in_order)
    return n


@njit(cache=True, nogil=True)
def _slide_max(src: np.ndarray, w: int, dst: np.ndarray, g: np.ndarray, h: np.ndarray) -> None:
    """dst[i, j] = max(src[i:i+w, j]) (van Herk / Gil-Werman, O(n) per line); pass transposed
    views for the window along the second axis. g, h: scratch of length >= src.shape[0]."""
    n = src.shape[0]
    for j in range(src.shape[1]):
        for i in range(n):
            v = src[i, j]
            g[i] = v if i % w == 0 else max(g[i - 1], v)
        for i in range(n - 1, -1, -1):
            v = src[i, j]
            h[i] = v if (i == n - 1 or (i + 1) % w == 0) else max(h[i + 1], v)
        for i in range(n - w + 1):
            dst[i, j] = max(h[i], g[i + w - 1])


@njit(cache=True, nogil=True)
def level_map(hm: np.ndarray, dx: int, dy: int, dz: int, height: int, support: int) -> np.ndarray:
    """Resting level of a (dx, dy, dz) box at every anchor: int32 (L-dx+1, W-dy+1), -1 = infeasible."""
    return counted_levels(hm, dx, dy, dz, height, support)[0]


@njit(cache=True, nogil=True)
def counted_levels(hm: np.ndarray, dx: int, dy: int, dz: int, height: int, support: int) -> tuple[np.ndarray, int]:
    """(level_map, how many of its anchors are feasible)."""
    length, width = hm.shape
    nx = length - dx + 1
    ny = width - dy + 1
    out = np.full((max(nx, 0), max(ny, 0)), -1, dtype=np.int32)
    if nx <= 0 or ny <= 0 or dz > height:
        return out, 0
    if support == CORNERS:
        buf = np.empty((nx * ny, 3), dtype=np.int32)
        passed = _corner_pass(hm, dx, dy, dz, height, buf)
        if passed == 0:
            return out, 0
        if _few_pass(passed, dx, dy, length, width):
            n = _footprints_rest(hm, dx, dy, dz, height, buf, passed)
            for t in range(n):
                out[buf[t, 0], buf[t, 1]] = buf[t, 2]
            return out, n
    return out, _window_levels(hm, dx, dy, dz, height, support, out)


@njit(cache=True, nogil=True)
def _corner_pass(hm: np.ndarray, dx: int, dy: int, dz: int, height: int, buf: np.ndarray) -> int:
    """Corners' cheap per-anchor test (four corners level, z + dz <= H): the anchors that pass, listed
    (x, y, z) in x-major order in buf; returns how many."""
    nx = hm.shape[0] - dx + 1
    ny = hm.shape[1] - dy + 1
    passed = 0
    for x in range(nx):
        x1 = x + dx - 1
        for y in range(ny):
            z = hm[x, y]
            y1 = y + dy - 1
            if z + dz <= height and hm[x1, y] == z and hm[x, y1] == z and hm[x1, y1] == z:
                buf[passed, 0] = x
                buf[passed, 1] = y
                buf[passed, 2] = z
                passed += 1
    return passed


@njit(cache=True, nogil=True)
def _few_pass(passed: int, dx: int, dy: int, length: int, width: int) -> bool:
    """Whether checking the footprints of the `passed` anchors directly beats the two sliding-window
    passes (as in the nearly full containers that the every-cell fallback meets)."""
    return passed * dx * dy <= 4 * length * width


@njit(cache=True, nogil=True)
def _footprints_rest(
    hm: np.ndarray, dx: int, dy: int, dz: int, height: int, buf: np.ndarray, passed: int
) -> int:
    """Keeps, in order, the first `passed` anchors of buf whose footprint rests at the corners' level;
    returns how many."""
    n = 0
    for t in range(passed):
        x = buf[t, 0]
        y = buf[t, 1]
        if rest_level(hm, x, y, dx, dy, dz, height, CORNERS) >= 0:
            buf[n, 0] = x
            buf[n, 1] = y
            buf[n, 2] = buf[t, 2]
            n += 1
    return n


@njit(cache=True, nogil=True)
def _window_levels(hm: np.ndarray, dx: int, dy: int, dz: int, height: int, support: int, out: np.ndarray) -> int:
    """level_map by sliding windows into `out` (all -1 on entry); returns the feasible anchors' count."""
    length, width = hm.shape
    nx = length - dx + 1
    ny = width - dy + 1
    line = max(length, width)
    g = np.empty(line, dtype=np.int32)
    h = np.empty(line, dtype=np.int32)
    tmp = np.empty((nx, width), dtype=np.int32)
    wmax = np.empty((nx, ny), dtype=np.int32)
    _slide_max(hm, dx, tmp, g, h)
    _slide_max(tmp.T, dy, wmax.T, g, h)
    n = 0
    if support == FULL:
        # window min via max of the negated map
        neg = -hm
        _slide_max(neg, dx, tmp, g, h)
        wneg = np.empty((nx, ny), dtype=np.int32)
        _slide_max(tmp.T, dy, wneg.T, g, h)
        for x in range(nx):
            for y in range(ny):
                z = wmax[x, y]
                if z == -wneg[x, y] and z + dz <= height:
                    out[x, y] = z
                    n += 1
        return n
    for x in range(nx):
        for y in range(ny):
            z = wmax[x, y]
            if z + dz > height:
                continue
            x1 = x + dx - 1
            y1 = y + dy - 1
            if support == CORNERS and (hm[x, y] != z or hm[x1, y] != z or hm[x, y1] != z or hm[x1, y1] != z):
                continue
            out[x, y] = z
            n += 1
    return n


@njit(cache=True, nogil=True)
def feasible_anchors(
    hm: np.ndarray, dx: int, dy: int, dz: int, height: int, support: int, buf: np.ndarray
) -> int:
    """The feasible anchors of level_map, listed: buf[t] = (x, y, z) for t < n in x-major order, returns
    n (buf: int32, at least (L-dx+1) (W-dy+1) rows of 3). Under corners, where few anchors pass the
    four-corner test (the full containers a search passes on its way), only those are listed and
    checked, with no map of the rest to fill and read."""
    length, width = hm.shape
    nx = length - dx + 1
    ny = width - dy + 1
    if nx <= 0 or ny <= 0 or dz > height:
        return 0
    if support == CORNERS:
        passed = _corner_pass(hm, dx, dy, dz, height, buf)
        if passed == 0:
            return 0
        if _few_pass(passed, dx, dy, length, width):
            return _footprints_rest(hm, dx, dy, dz, height, buf, passed)
    levels = np.full((nx, ny), -1, dtype=np.int32)
    _window_levels(hm, dx, dy, dz, height, support, levels)
    n = 0
    for x in range(nx):
        for y in range(ny):
            z = levels[x, y]
            if z >= 0:
                buf[n, 0] = x
                buf[n, 1] = y
                buf[n, 2] = z
                n += 1
    return n


@njit(cache=True, nogil=True)
def rests_anywhere(hm: np.ndarray, dx: int, dy: int, dz: int, height: int, support: int) -> bool:
    """Whether a (dx, dy, dz) box rests somewhere on `hm`: (level_map(...) >= 0).any(), stopping at the
    first resting place. Under corners each anchor is refused by its four corners in a few reads, so the
    scan stops early or stays cheap; the other rules take level_map's sliding windows."""
    length, width = hm.shape
    if dx > length or dy > width or dz > height:
        return False
    if support != CORNERS:
        return bool((level_map(hm, dx, dy, dz, height, support) >= 0).any())
    for x in range(length - dx + 1):
        for y in range(width - dy + 1):
            if rest_level(hm, x, y, dx, dy, dz, height, CORNERS) >= 0:
                return True
    return False


@njit(cache=True, nogil=True)
def rank_cells(
    heights: np.ndarray,
    c_lo: int,
    c_hi: int,
    height: int,
    ext: np.ndarray,
    support: int,
    scorer: int,
    weights: np.ndarray,
    in_order: bool,
    k: int,
    enough: int,
    out_s: np.ndarray,
    out_i: np.ndarray,
    limits: tuple,
    skip: np.ndarray,
    seen: np.ndarray,
) -> int:
    """Ranking over every cell of containers c_lo..c_hi-1 and every orientation. Fills the top-k;
    in_order: stops at the first container once `enough` are held (rank_points). skip, seen: as in
    rank_points, for every cell of the container."""
    n = 0
    scratch = np.empty(N_FEATURES, dtype=np.float64)
    weighed = bears(limits)
    length, width = heights.shape[1], heights.shape[2]
    anchors = np.empty((length * width, 3), dtype=np.int32)
    for c in range(c_lo, c_hi):
        if in_order and n >= enough:
            break  # later containers cannot displace these (kernels docstring)
        if skip[c] or not has_room(limits, c):
            continue
        if seen[c] == 0:
            seen[c] = SEEN_EMPTY
        hm = heights[c]
        sat = np.zeros((0, 0), dtype=np.int64)
        for o in range(ext.shape[0]):
            dx = ext[o, 0]
            dy = ext[o, 1]
            dz = ext[o, 2]
            feasible = feasible_anchors(hm, dx, dy, dz, height, support, anchors)
            if feasible == 0:
                continue  # most orientations in the full containers before the one that takes the box
            nx = length - dx + 1
            ny = width - dy + 1
            # The footprint's sums of every feasible anchor, from window maps where that is cheaper than
            # a walk of each footprint (many feasible anchors, e.g. an empty floor): same integers.
            maps = scorer == SCORE_FEATURES and feasible * dx * dy > 2 * (length * ny * dy + nx * ny * dx)
            counts = np.zeros((0, 0), dtype=np.int32)
            if maps:
                if sat.shape[0] == 0:
                    sat = np.zeros((length + 1, width + 1), dtype=np.int64)
                    _summed_area(hm, sat)
                counts = max_counts(hm, dx, dy)
            for t in range(feasible):
                x = anchors[t, 0]
                y = anchors[t, 1]
                z = anchors[t, 2]
                if maps:
                    below = sat[x + dx, y + dy] - sat[x, y + dy] - sat[x + dx, y] + sat[x, y]
                    features_from(hm, c, x, y, z, dx, dy, dz, height, below, counts[x, y], scratch)
                    s = _weighed(weights, scratch)
                else:
                    s = candidate_score(hm, c, x, y, z, dx, dy, dz, height, scorer, weights, scratch)
                # the load-bearing walk only for a candidate that would enter the top-k: what would
                # not enter changes nothing, feasible or not (every cell makes that most of them);
                # unwalked, it counts as a fit for `seen` (a container is noted empty only surely)
                if weighed and _slot(k, n, s, c, x, y, o, out_s, out_i, in_order) >= k:
                    seen[c] = SEEN_FIT
                    continue
                if weighed and not _spread(limits, c, x, y, dx, dy, z, hm, False):
                    continue
                seen[c] = SEEN_FIT
                n = _push_topk(k, n, s, c, x, y, z, o, out_s, out_i, in_order)
    return n


@njit(cache=True, nogil=True)
def _summed_area(hm: np.ndarray, sat: np.ndarray) -> None:
    """sat[i, j] = sum(hm[:i, :j]); sat has shape (L + 1, W + 1), row and column 0 stay zero."""
    for i in range(hm.shape[0]):
        run = 0
        for j in range(hm.shape[1]):
            run += hm[i, j]
            sat[i + 1, j + 1] = sat[i, j + 1] + run


@njit(cache=True, nogil=True)
def scan(
    heights: np.ndarray,
    c_lo: int,
    c_hi: int,
    height: int,
    ext: np.ndarray,
    support: int,
    mode: int,
    out: np.ndarray,
    limits: tuple,
) -> bool:
    """The baselines' scan over every anchor. out <- (c, x, y, z, o) of the chosen one.

    MODE_FIRST (first fit): orientation outermost, then container, then the top view row by row
    (y outer, x inner); the first feasible anchor wins.
    MODE_LOWEST / MODE_HIGHEST (floor / column building): the lowest / highest resting level z over
    all containers and orientations; ties go to the earlier container, then row-major scan order
    (y, then x), then the earlier orientation.
    MODE_DBL (deepest-bottom-left): the least key (c, z, x, y, o): containers in order, then the
    lowest level, then the lowest x, then y.
    MODE_HM (heightmap minimisation, Wang & Hauser 2019): the least key (c, d, z, x, y, o), d the
    increase of the top view's sum, dx * dy * (z + dz) - sum(footprint): the box's volume plus the
    void it traps under itself.
    """
    weighed = bears(limits)
    found = False
    best_z = 0
    best_c = 0
    best_x = 0
    best_y = 0
    best_o = 0
    best_d = 0
    # HM's footprint sums: one summed-area table per container, built once for every orientation;
    # the other modes need none (a placeholder keeps the variable typed)
    n_sat = c_hi - c_lo if mode == MODE_HM else 0
    shape = (heights.shape[1] + 1, heights.shape[2] + 1) if mode == MODE_HM else (1, 1)
    sats = np.zeros((max(n_sat, 1), shape[0], shape[1]), dtype=np.int64)
    for t in range(n_sat):
        _summed_area(heights[c_lo + t], sats[t])
    for o in range(ext.shape[0]):
        dx = ext[o, 0]
        dy = ext[o, 1]
        dz = ext[o, 2]
        for c in range(c_lo, c_hi):
            if not has_room(limits, c):
                continue
            hm = heights[c]
            levels = level_map(hm, dx, dy, dz, height, support)
            sat = sats[c - c_lo] if mode == MODE_HM else sats[0]
            for y in range(levels.shape[1]):
                for x in range(levels.shape[0]):
                    z = levels[x, y]
                    if z < 0 or (weighed and not _spread(limits, c, x, y, dx, dy, z, hm, False)):
                        continue
                    if mode == MODE_FIRST:
                        out[0], out[1], out[2], out[3], out[4] = c, x, y, z, o
                        return True
                    if mode == MODE_DBL:
                        if not found or (c, z, x, y, o) < (best_c, best_z, best_x, best_y, best_o):
                            found = True
                            best_z, best_c, best_x, best_y, best_o = z, c, x, y, o
                        continue
                    if mode == MODE_HM:
                        below = sat[x + dx, y + dy] - sat[x, y + dy] - sat[x + dx, y] + sat[x, y]
                        d = dx * dy * (z + dz) - below
                        if not found or (c, d, z, x, y, o) < (best_c, best_d, best_z, best_x, best_y, best_o):
                            found = True
                            best_d, best_z, best_c, best_x, best_y, best_o = d, z, c, x, y, o
                        continue
                    strictly = (mode == MODE_LOWEST and z < best_z) or (mode == MODE_HIGHEST and z > best_z)
                    tie_won = z == best_z and (c, y, x, o) < (best_c, best_y, best_x, best_o)
                    if not found or strictly or tie_won:
                        found = True
                        best_z, best_c, best_x, best_y, best_o = z, c, x, y, o
    if found:
        out[0], out[1], out[2], out[3], out[4] = best_c, best_x, best_y, best_z, best_o
    return found


@njit(cache=True, nogil=True)
def apply_box(hm: np.ndarray, x: int, y: int, dx: int, dy: int, top: int) -> None:
    """Set the footprint to the box's top level."""
    for i in range(x, x + dx):
        for j in range(y, y + dy):
            hm[i, j] = top


@njit(cache=True, nogil=True)
def update_points(
    points: np.ndarray, n_points: int, c: int, x: int, y: int, dx: int, dy: int, length: int, width: int
) -> int:
    """Search-space update after placing a box in container c; returns the new point count.

    Points of container c inside the half-open footprint [x, x+dx) x [y, y+dy) are removed, except
    the box's own corner (x, y), which stays as the anchor for stacking on its top. Then the
    box's corners (x, y), (x+dx, y), (x, y+dy), (x+dx, y+dy) are added where not present. Points
    on the far walls (x = L or y = W) are kept: the anchors with negative offsets use them.
    Rows stay grouped by ascending container. `points` must have room for n_points + 4 rows.
    """
    m = 0
    for p in range(n_points):
        pc = points[p, 0]
        px = points[p, 1]
        py = points[p, 2]
        inside = pc == c and x <= px < x + dx and y <= py < y + dy and not (px == x and py == y)
        if not inside:
            points[m, 0] = pc
            points[m, 1] = px
            points[m, 2] = py
            m += 1
    for corner in range(4):
        qx = x + dx if corner & 1 else x
        qy = y + dy if corner & 2 else y
        if qx > length or qy > width:
            continue
        present = False
        for p in range(m):
            if points[p, 0] == c and points[p, 1] == qx and points[p, 2] == qy:
                present = True
                break
        if not present:
            # insert keeping the rows grouped by container (ascending c, stable): rank_points
            # relies on it to stop early in "in_order" mode
            t = m
            while t > 0 and points[t - 1, 0] > c:
                points[t, 0] = points[t - 1, 0]
                points[t, 1] = points[t - 1, 1]
                points[t, 2] = points[t - 1, 2]
                t -= 1
            points[t, 0] = c
            points[t, 1] = qx
            points[t, 2] = qy
            m += 1
    return m


def unlimited(room: np.ndarray) -> tuple:
    """The `limits` of a box when no load bearing is tracked: the payload room per container only, and
    placeholder arrays of the right types for the rest (one compiled specialisation serves both)."""
    return (0.0, room, False, _NO_OWNERS, _NO_PTR, _NO_IDX, _NO_FLOAT, _NO_FLOAT, _NO_FLOAT)


_NO_OWNERS = np.full((1, 1, 1), -1, dtype=np.int32)
_NO_PTR = np.zeros(1, dtype=np.int64)
_NO_IDX = np.zeros(0, dtype=np.int64)
_NO_FLOAT = np.zeros(0, dtype=np.float64)


def warm_up() -> None:
    """Compile (or load from cache) every kernel with the argument types used at run time."""
    heights = np.zeros((2, 6, 5), dtype=np.int32)
    ext = np.array([[2, 2, 2], [3, 1, 2]], dtype=np.int64)
    alphas = np.array([0.75, 1.0, 1.0, 0.01, 1.0], dtype=np.float64)
    weights = np.zeros(N_FEATURES, dtype=np.float64)
    points = np.zeros((8, 3), dtype=np.int32)
    out_s = np.empty(4, dtype=np.float64)
    out_i = np.empty((4, 5), dtype=np.int64)
    out = np.empty(5, dtype=np.int64)
    n = update_points(points, 1, 0, 0, 0, 2, 2, 6, 5)
    apply_box(heights[0], 0, 0, 2, 2, 2)
    room = np.full(2, np.inf, dtype=np.float64)
    lim = unlimited(room)
    owners = np.full((2, 6, 5), -1, dtype=np.int32)
    owners[0, :2, :2] = 0
    ptr = np.zeros(2, dtype=np.int64)
    one = np.ones(1, dtype=np.float64)
    bearing = (1.0, room, True, owners, ptr, _NO_IDX, _NO_FLOAT, one, np.zeros(1, dtype=np.float64))
    admissible(bearing, 0, 0, 0, 2, 2, 2, heights[0])
    carry(bearing, 0, 0, 0, 2, 2, 2, heights[0])
    for support in (NONE, CORNERS, FULL):
        rest_level(heights[0], 0, 0, 2, 2, 2, 9, support)
        for in_order in (False, True):
            for scorer, w in ((SCORE_STABILITY, alphas), (SCORE_FEATURES, weights)):
                skip, seen = np.zeros(2, dtype=np.uint8), np.zeros(2, dtype=np.uint8)
                top = (in_order, 4, 4, out_s, out_i, lim, skip, seen)
                rank_points(heights, 9, points, n, ext, support, scorer, w, *top)
                rank_cells(heights, 0, 2, 9, ext, support, scorer, w, *top)
        for mode in (MODE_FIRST, MODE_LOWEST, MODE_HIGHEST, MODE_DBL, MODE_HM):
            scan(heights, 0, 2, 9, ext, support, mode, out, lim)
    dims = np.zeros((0, 3), dtype=np.int64)
    rescore_dead_gaps(out_s, out_i, 0, ext, dims, reach_floor(np.array([2, 3], dtype=np.int64), 9), 0.5, 0.5, True)


@njit(cache=True, nogil=True)
def reach_floor(sides: np.ndarray, n: int) -> np.ndarray:
    """best[v] for v in 0..n: the largest length <= v that a row of the given sides fills exactly
    (each side used any number of times), so v - best[v] is what such a row cannot use of a gap of v.

    sides: int64 (m,), each >= 1. Returns int64 (n + 1,); best[0] = 0.
    """
    filled = np.zeros(n + 1, dtype=np.bool_)
    filled[0] = True
    for v in range(1, n + 1):
        for s in sides:
            if s <= v and filled[v - s]:
                filled[v] = True
                break
    best = np.zeros(n + 1, dtype=np.int64)
    last = 0
    for v in range(n + 1):
        if filled[v]:
            last = v
        best[v] = last
    return best


@njit(cache=True, nogil=True)
def rescore_dead_gaps(
    out_s: np.ndarray,
    out_i: np.ndarray,
    n: int,
    ext: np.ndarray,
    dims: np.ndarray,
    best: np.ndarray,
    w_top: float,
    w_side: float,
    in_order: bool,
) -> None:
    """feature_score's re-ranking (service/policies/scored.py, RERANK_TERMS) of a ranked top-n in place.

    dims: int64 (n, 3), the length, width and height of each row's container. Each score loses w_top *
    (g - best[g]) / height for the gap g above the box and w_side * ((gx - best[gx]) / length + (gy -
    best[gy]) / width) for the gaps to the far walls; best is reach_floor's table. The rows are then
    re-sorted, stably, by (c when in_order, -score): ties keep their order.
    """
    for t in range(n):
        o = out_i[t, 4]
        length, width, height = dims[t, 0], dims[t, 1], dims[t, 2]
        top = height - out_i[t, 3] - ext[o, 2]
        gx = length - out_i[t, 1] - ext[o, 0]
        gy = width - out_i[t, 2] - ext[o, 1]
        out_s[t] = out_s[t] - w_top * (top - best[top]) / height - w_side * (
            (gx - best[gx]) / length + (gy - best[gy]) / width
        )
    row = np.empty(5, dtype=out_i.dtype)
    for t in range(1, n):
        s = out_s[t]
        for v in range(5):
            row[v] = out_i[t, v]
        j = t - 1
        while j >= 0 and (
            (in_order and out_i[j, 0] > row[0]) or ((not in_order or out_i[j, 0] == row[0]) and out_s[j] < s)
        ):
            out_s[j + 1] = out_s[j]
            for v in range(5):
                out_i[j + 1, v] = out_i[j, v]
            j -= 1
        out_s[j + 1] = s
        for v in range(5):
            out_i[j + 1, v] = row[v]
