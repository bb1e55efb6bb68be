"""Plain NumPy references of the paper's rules: the obvious loops, for the tests to compare with.

Nothing here is fast; everything is written straight from the equations (Eq. 1, 10-16) and the
readings of docs/granular-balls.md, with M x M and n x M matrices where convenient.
"""

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components


def ball_stats(X, idx, w=None):
    """Centre (mean) and radius (mean distance to the centre) of the rows ``idx`` (Eq. 11),
    each row weighted by ``w[row]`` when given."""
    weights = None if w is None else w[idx]
    c = np.average(X[idx].astype(np.float64), axis=0, weights=weights)
    return c, np.average(np.linalg.norm(X[idx] - c, axis=1), weights=weights)


def split(X, min_capacity, capacity_mode="reject", split_test="dm", split_iterations=0, w=None):
    """Algorithm 2: the balls of ``X`` as a list of sorted index arrays. ``split_iterations``
    2-means steps refine the paper's seeds before the cut (0: the paper). With row weights
    ``w``, a ball's capacity is its total weight, and its centre, radius, 2-means steps and
    Eq. 13's test are weighted."""
    X = np.asarray(X, dtype=np.float64)
    w = np.ones(X.shape[0]) if w is None else np.asarray(w, dtype=np.float64)
    frontier = [np.arange(X.shape[0])]
    balls = []
    while frontier:
        nxt = []
        for idx in frontier:
            children = _try_split(X, w, idx, min_capacity, capacity_mode, split_test,
                                  split_iterations)
            if children is None:
                balls.append(np.sort(idx))
            else:
                nxt.extend(children)
        frontier = nxt
    return balls


def _try_split(X, w, idx, min_capacity, capacity_mode, split_test, split_iterations):
    if idx.shape[0] < 2 or w[idx].sum() < min_capacity:
        return None
    c, u = ball_stats(X, idx, w)
    to_c = np.linalg.norm(X[idx] - c, axis=1)
    if to_c.max() == 0.0:
        return None
    z1 = X[idx[np.argmax(to_c)]]
    z2 = X[idx[np.argmax(np.linalg.norm(X[idx] - z1, axis=1))]]
    s1, s2 = (c + z1) / 2, (c + z2) / 2
    for _ in range(split_iterations):
        first = ((X[idx] - s1) ** 2).sum(axis=1) <= ((X[idx] - s2) ** 2).sum(axis=1)
        if first.all() or not first.any():
            break
        s1 = np.average(X[idx[first]], axis=0, weights=w[idx[first]])
        s2 = np.average(X[idx[~first]], axis=0, weights=w[idx[~first]])
    first = ((X[idx] - s1) ** 2).sum(axis=1) <= ((X[idx] - s2) ** 2).sum(axis=1)
    a1, a2 = idx[first], idx[~first]
    if a1.size == 0 or a2.size == 0:
        return None
    if capacity_mode == "reject" and min(w[a1].sum(), w[a2].sum()) < min_capacity:
        return None
    if split_test == "dm":
        dm_weight = (w[a1].sum() * ball_stats(X, a1, w)[1]
                     + w[a2].sum() * ball_stats(X, a2, w)[1]) / w[idx].sum()
        if not u > dm_weight:
            return None
    return [a1, a2]


def merge(centers, radii, radius_scale=1.0):
    """Eq. 14 on all pairs (radii times ``radius_scale``), then connected components."""
    m = centers.shape[0]
    radii = radii * radius_scale
    dist = np.linalg.norm(centers[:, None, :] - centers[None, :, :], axis=2)
    gap = dist - (radii[:, None] + radii[None, :])
    off_diagonal = ~np.eye(m, dtype=bool)
    x = np.maximum(((gap < 0) & off_diagonal).sum(axis=1), 1)
    omega = np.minimum(radii[:, None], radii[None, :]) / np.minimum(x[:, None], x[None, :])
    joined = (gap < omega) & off_diagonal
    return connected_components(csr_matrix(joined), directed=False)[1]


def ratios(Q, centers, radii):
    """(|z - c_i| / u_i, |z - c_i|) for every query and ball (u = 0: 0 at the centre, else inf)."""
    dist = np.linalg.norm(np.asarray(Q, np.float64)[:, None, :] - centers[None, :, :], axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(radii > 0, dist / np.where(radii > 0, radii, 1.0),
                         np.where(dist == 0, 0.0, np.inf))
    return ratio, dist


def assign(Q, centers, radii):
    """Eq. 16: the ball with the smallest |z - c_i| / u_i (u = 0: 0 at the centre, else inf)."""
    ratio, dist = ratios(Q, centers, radii)
    best = np.argmin(ratio, axis=1)
    none_finite = ~np.isfinite(ratio[np.arange(len(best)), best])
    best[none_finite] = np.argmin(dist[none_finite], axis=1)
    return best


def ratio_tree_search(q, tree, shrink):
    """Eq. 16's search over ``_kdtree.build``'s tree as the plain loop it specifies: depth first,
    the child whose box is nearer first (the left one on a tie), a node skipped where its bound
    (distance to its box / its largest radius) exceeds ``shrink`` times the best ratio so far,
    ties to the smallest ball id; where every ratio is inf, the same with every radius 1. With
    ``shrink`` < 1 its answers are ``predict_eps``'s, which depend on this order."""
    left, right, box_min, box_max, max_u, ball, center, radius = (
        tree[0], tree[1], tree[4], tree[5], tree[6], tree[7], tree[8], tree[9])
    lo, hi = tree[2], tree[3]

    def ratio(dist, u):
        return dist / u if u > 0 else (0.0 if dist == 0 else np.inf)

    def norm(e):                      # summed coordinate by coordinate, as the kernels sum it
        s = 0.0
        for v in e:
            s += v * v
        return float(np.sqrt(s))

    for use_radii in (True, False):
        best, best_ball, stack = np.inf, -1, [(0, 0.0)]
        while stack:
            t, key = stack.pop()
            if key > best * shrink:
                continue
            if left[t] < 0:
                for p in range(lo[t], hi[t]):
                    r = ratio(norm(q - center[p]), radius[p] if use_radii else 1.0)
                    if r < best or (r == best and ball[p] < best_ball):
                        best, best_ball = r, ball[p]
                continue
            gaps = [norm(q - np.clip(q, box_min[c], box_max[c])) for c in (left[t], right[t])]
            order = [(right[t], gaps[1]), (left[t], gaps[0])]
            if gaps[0] > gaps[1]:
                order.reverse()
            for c, gap in order:     # the nearer child pushed last, so searched first
                bound = ratio(gap, max_u[c] if use_radii else 1.0)
                if bound <= best * shrink:
                    stack.append((c, bound))
        if best < np.inf:
            break
    return best_ball


def kneighbors(Q, X, ball_of_row, cluster_of_row, query_ball, query_cluster, k, scope,
               centers=None, extents=None):
    """Brute-force k nearest rows in the query's ball / cluster / everywhere, the scope widening
    (ball -> cluster -> all) when it holds fewer than k rows. Ties: smaller index first.
    "ball_or_global" (needs the balls' ``centers`` and ``extents``, each ball's largest distance
    of a row to its centre): "ball" for a query within its ball's extent (up to a relative 1e-12,
    as a row at the extent may round above it), "global" otherwise."""
    X = np.asarray(X, np.float64)
    out_d, out_i = [], []
    for q, b, c in zip(np.asarray(Q, np.float64), query_ball, query_cluster):
        in_ball = np.flatnonzero(ball_of_row == b)
        in_cluster = np.flatnonzero(cluster_of_row == c)
        row_scope = scope
        if scope == "ball_or_global":
            row_scope = "ball" if np.linalg.norm(q - centers[b]) <= extents[b] * (1 + 1e-12) else "global"
        if row_scope == "ball" and in_ball.size >= k:
            cand = in_ball
        elif row_scope != "global" and in_cluster.size >= k:
            cand = in_cluster
        else:
            cand = np.arange(X.shape[0])
        d = np.sqrt(((X[cand] - q) ** 2).sum(axis=1))
        pick = np.lexsort((cand, d))[:k]
        out_d.append(d[pick])
        out_i.append(cand[pick])
    return np.array(out_d), np.array(out_i)


def weights(distances):
    """Eq. 1 row by row: zeta_i = 1 - d_i / sum d, W_i = zeta_i / sum zeta (k = 1: 1; d = 0: equal)."""
    out = []
    for d in np.asarray(distances, np.float64):
        if d.size == 1:
            out.append([1.0])
        elif d.sum() == 0:
            out.append([1.0 / d.size] * d.size)
        else:
            zeta = [1 - di / d.sum() for di in d]
            out.append([z / sum(zeta) for z in zeta])
    return np.array(out)


def nearest_centres(centers, k):
    """All pairwise distances, and each centre's k nearest other centres (ties: smaller id)."""
    dist = np.linalg.norm(centers[:, None, :] - centers[None, :, :], axis=2)
    nbrs = [[j for j in np.argsort(dist[i], kind="stable") if j != i][:k] for i in range(len(centers))]
    return dist, nbrs


def parts_of(m, edges):
    """Each ball's part of the graph, parts numbered by their smallest ball."""
    up = list(range(m))

    def top(i):
        while up[i] != i:
            i = up[i]
        return i

    for a, b in edges:
        ra, rb = top(a), top(b)
        up[max(ra, rb)] = min(ra, rb)       # a part's root is its smallest ball
    roots = [top(i) for i in range(m)]
    ids = {r: n for n, r in enumerate(sorted(set(roots)))}
    return [ids[r] for r in roots]


def bridges(dist, core, edges):
    """The edges that join the graph's parts (balls.joining_edges): in rounds, every part
    but the largest (most balls; ties: the lowest number) takes the nearest pair of centres from
    it to another part (ties: the smaller pair), weighing max(d, core_i, core_j)."""
    m = dist.shape[0]
    added = {}
    while True:
        part = parts_of(m, edges + list(added))
        n_parts = max(part) + 1
        if n_parts == 1:
            return added
        sizes = [part.count(p) for p in range(n_parts)]
        largest = sizes.index(max(sizes))
        for p in range(n_parts):
            if p == largest:
                continue
            pairs = [(dist[i, j], (min(i, j), max(i, j))) for i in range(m) if part[i] == p
                     for j in range(m) if part[j] != p]
            d, (a, b) = min(pairs)
            added[a, b] = max(d, core[a], core[b])


def density_merge(centers, radii, sizes, min_samples, min_cluster_size, k, listed=None):
    """The density merge (granular_ball/_density.py) from its definitions: core distances, the
    mutual-reachability graph of each ball's k nearest centres, Kruskal's forest, HDBSCAN's
    condensed tree and excess-of-mass selection with ball masses, noise joined along the forest.
    ``listed`` (M, k), if given, lists each ball's k neighbours in place of the exact ones (an
    approximate search)."""
    m = centers.shape[0]
    k = min(k, m - 1)
    if k == 0:
        return np.zeros(m, dtype=int)
    dist, nbrs = nearest_centres(centers, k)
    if listed is not None:
        nbrs = [[int(j) for j in row] for row in listed]
    core = np.array(radii, dtype=np.float64)
    for i in range(m):
        if sizes[i] >= min_samples:
            continue
        masses = sizes[i] + np.cumsum(sizes[nbrs[i]])
        reached = np.flatnonzero(masses >= min_samples)
        j = nbrs[i][reached[0]] if reached.size else nbrs[i][-1]
        core[i] = max(core[i], dist[i, j])
    weight = {}
    for i in range(m):
        for j in nbrs[i]:
            weight[min(i, j), max(i, j)] = max(dist[i, j], core[i], core[j])
    weight.update(bridges(dist, core, list(weight)))
    edges = sorted(weight, key=lambda e: (weight[e], e))
    scale = max(max(weight.values()), radii.max())
    if scale == 0:
        return np.zeros(m, dtype=int)
    floor = scale * 1e-12
    # Kruskal: the forest, and the hierarchy as nested (height, members, left, right) tuples.
    comp = {i: (None, [i], None, None) for i in range(m)}
    owner = list(range(m))
    forest = []
    for a, b in edges:
        ca, cb = owner[a], owner[b]
        if ca == cb:
            continue
        forest.append((a, b))
        ta, tb = comp.pop(ca), comp.pop(cb)
        comp[ca] = (weight[a, b], ta[1] + tb[1], ta, tb)
        for i in tb[1]:
            owner[i] = ca
    trees = sorted(comp.values(), key=lambda t: min(t[1]))

    def mass(t):
        return sum(sizes[i] for i in t[1])

    clusters = []  # dicts: birth, stability, parent, balls that fell out in it

    def new_cluster(birth, parent):
        clusters.append({"birth": birth, "stab": 0.0, "parent": parent, "balls": []})
        return len(clusters) - 1

    def fall(c, members, lam):
        clusters[c]["stab"] += sum(sizes[i] for i in members) * (lam - clusters[c]["birth"])
        clusters[c]["balls"] += list(members)

    def walk(t, c):
        if t[0] is None:
            fall(c, t[1], 1.0 / max(core[t[1][0]], floor))
            return
        lam = 1.0 / max(t[0], floor)
        if mass(t[2]) >= min_cluster_size and mass(t[3]) >= min_cluster_size:
            clusters[c]["stab"] += mass(t) * (lam - clusters[c]["birth"])
            for child in (t[2], t[3]):
                walk(child, new_cluster(lam, c))
            return
        for child in (t[2], t[3]):
            if mass(child) >= min_cluster_size:
                walk(child, c)
            else:
                fall(c, child[1], lam)

    new_cluster(0.0, -1)
    big = [t for t in trees if mass(t) >= min_cluster_size]
    for t in trees:
        if mass(t) < min_cluster_size:
            fall(0, t[1], 0.0)
        else:
            walk(t, 0 if len(big) == 1 else new_cluster(0.0, 0))
    # Excess of mass, leaves first (a child is numbered after its parent).
    best = [c["stab"] for c in clusters]
    chosen = [True] * len(clusters)
    for c in range(len(clusters) - 1, 0, -1):
        kids = [j for j in range(len(clusters)) if clusters[j]["parent"] == c]
        if kids and sum(best[j] for j in kids) > clusters[c]["stab"]:
            best[c], chosen[c] = sum(best[j] for j in kids), False
    labels = np.full(m, -1)

    def below(c):
        return clusters[c]["balls"] + [i for j in range(len(clusters))
                                       if clusters[j]["parent"] == c for i in below(j)]

    def select(c):
        if c > 0 and chosen[c]:
            labels[below(c)] = labels.max() + 1
        else:
            for j in range(len(clusters)):
                if clusters[j]["parent"] == c:
                    select(j)

    select(0)
    # Noise: along the forest, ascending; an unlabelled group takes the label of the endpoint
    # that connects it to a labelled group.
    group = {i: {i} for i in range(m)}
    for a, b in forest:
        ga, gb = group[a], group[b]
        for g, other in ((ga, b), (gb, a)):
            if all(labels[i] < 0 for i in g) and labels[other] >= 0:
                labels[list(g)] = labels[other]
        union = ga | gb
        for i in union:
            group[i] = union
    for i in range(m):
        if labels[i] < 0:
            labels[list(group[i])] = labels.max() + 1
    return labels
