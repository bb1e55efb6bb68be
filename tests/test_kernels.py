"""Each kernel against the plain NumPy reference of tests/reference.py, on random data."""

import pickle

import numpy as np
import pytest
import reference as ref
from helpers import ball_sets, canonical, same_partition

from granular_ball import (
    GranularBallClustering,
    GranularBallRegressor,
    _assign,
    _density,
    _kdtree,
    _split,
    _tree,
)
from granular_ball import balls as balls_module
from granular_ball.balls import (
    merge_by_density,
    merge_overlapping,
    nearest_centres,
    split_tree,
)
from granular_ball.regression import similarity_weights


def random_data(kind, n, d, seed, dtype=np.float64):
    rng = np.random.default_rng(seed)
    if kind == "normal":
        X = rng.normal(size=(n, d))
    elif kind == "blobs":
        centers = rng.normal(scale=6.0, size=(4, d))
        X = centers[rng.integers(0, 4, n)] + rng.normal(size=(n, d))
    elif kind == "uniform":
        X = rng.uniform(size=(n, d))
    else:  # "duplicates": few distinct rows, each repeated
        X = rng.normal(size=(max(n // 7, 1), d))[rng.integers(0, max(n // 7, 1), n)]
    return X.astype(dtype)


CASES = [
    ("normal", 300, 2, 10), ("blobs", 500, 3, 8), ("uniform", 257, 1, 5), ("normal", 200, 20, 10),
    ("duplicates", 200, 2, 4), ("blobs", 1000, 8, 20), ("normal", 60, 5, 1), ("uniform", 7, 2, 10),
]


def split_grid(test):
    """Every case of ``CASES`` with every capacity mode, split test and number of 2-means steps."""
    for name, values in (("iterations", [0, 3]), ("split_test", ["dm", "none"]),
                         ("capacity_mode", ["reject", "freeze"]), ("kind,n,d,eta", CASES)):
        test = pytest.mark.parametrize(name, values)(test)
    return test


@split_grid
def test_split_matches_reference(kind, n, d, eta, capacity_mode, split_test, iterations):
    X = random_data(kind, n, d, seed=n + d)
    gbc = GranularBallClustering(min_capacity=eta, capacity_mode=capacity_mode,
                                 split_test=split_test, split_iterations=iterations).fit(X)
    expected = ref.split(X, eta, capacity_mode, split_test, iterations)
    assert ball_sets(gbc.balls_) == canonical(expected)


def _sequential_sq(v):
    """The squared norm summed in index order, as the kernels do (NumPy's sum is pairwise)."""
    total = 0.0
    for x in v:
        total += x * x
    return total


def _reference_partition(X, w, order, lo, hi, s1, s2):
    """Plain Python form of the partition: test row i; if it is at least as near to s1 as
    to s2 keep it (i += 1), else swap it with row j (j -= 1); the children's weighted sums in
    the order the rows were tested."""
    X, w, order = X.copy(), w.copy(), order.copy()
    sums, weights = [np.zeros(X.shape[1]), np.zeros(X.shape[1])], [0.0, 0.0]
    i, j = lo, hi - 1
    while i <= j:
        second = int(_sequential_sq(X[i] - s1) > _sequential_sq(X[i] - s2))
        wi = w[i] if w.size else 1.0
        weights[second] += wi
        for k in range(X.shape[1]):
            sums[second][k] += wi * X[i, k]
        if second:
            X[[i, j]], order[[i, j]] = X[[j, i]], order[[j, i]]
            if w.size:
                w[[i, j]] = w[[j, i]]
            j -= 1
        else:
            i += 1
    c1 = sums[0] / (weights[0] if i > lo else 1.0)
    c2 = sums[1] / (weights[1] if hi > i else 1.0)
    return X, w, order, i, weights, c1, c2


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("n,d,seed", [(1, 2, 0), (2, 1, 1), (57, 3, 2), (400, 8, 3), (300, 1, 4)])
def test_partition_matches_reference(n, d, seed, weighted):
    """_split.two_way_partition (sides first, then branch-free moves) against the plain loop:
    the same rows in the same places, the same mid, weights and centres, bit for bit; on a
    sub-range, with ties (rounded data) and seeds that put every row on one side."""
    rng = np.random.default_rng(seed)
    X = np.round(rng.normal(size=(n + 6, d)), 1)
    w = rng.uniform(0.5, 2.0, n + 6) if weighted else np.empty(0)
    lo, hi = 3, n + 3
    for s1, s2 in [(X[lo], X[hi - 1]), (X[lo:hi].mean(0), X[lo:hi].mean(0)),
                   (np.full(d, 1e3), np.full(d, -1e3)), (rng.normal(size=d), rng.normal(size=d))]:
        ref = _reference_partition(X, w, np.arange(n + 6), lo, hi, s1, s2)
        Xk, wk, order = X.copy(), w.copy(), np.arange(n + 6)
        c1, c2 = np.empty(d), np.empty(d)
        mid, w1, w2 = _split.two_way_partition(Xk, wk, order, lo, hi, np.array(s1, dtype=float),
                                               np.array(s2, dtype=float), c1, c2,
                                               np.empty(n + 6, dtype=np.bool_))
        assert mid == ref[3] and (w1, w2) == tuple(ref[4])
        for got, expected in zip((Xk, wk, order, c1, c2), ref[:3] + ref[5:]):
            assert got.tobytes() == np.asarray(expected).tobytes()


def _reference_refine(X, w, s1, s2, iterations):
    """The 2-means steps in plain Python: each side's weighted mean of its rows, summed in row
    order, stopping when a side empties."""
    s1, s2 = s1.copy(), s2.copy()
    for _ in range(iterations):
        first = [_sequential_sq(x - s1) <= _sequential_sq(x - s2) for x in X]
        if all(first) or not any(first):
            break
        for side, s in ((True, s1), (False, s2)):
            total, weight = np.zeros(X.shape[1]), 0.0
            for x, wi, f in zip(X, w, first):
                if f == side:
                    weight += wi
                    for k in range(X.shape[1]):
                        total[k] += wi * x[k]
            s[:] = total / weight
    return s1, s2


@pytest.mark.parametrize("n,d,seed", [(2, 1, 0), (60, 3, 1), (500, 8, 2)])
def test_refine_seeds_matches_reference(n, d, seed):
    """_split.refine_seeds (both sums, weight 0 on the other side) against the plain form that
    adds a row to its own side only: the same seeds bit for bit, weighted or not."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d))
    for w in (np.empty(0), rng.uniform(0.5, 2.0, n)):
        s1, s2 = X[0] + 0.1, X[-1] - 0.1
        expected = _reference_refine(X, w if w.size else np.ones(n), s1, s2, 3)
        got1, got2 = s1.copy(), s2.copy()
        _split.refine_seeds(X, w, 0, n, got1, got2, 3, np.empty(d), np.empty(d))
        assert got1.tobytes() == expected[0].tobytes() and got2.tobytes() == expected[1].tobytes()


def test_tree_links_take_int32_where_they_fit(monkeypatch):
    """The split tree's links (tree_left, tree_right, tree_ball) are int32 while its fewer than
    2 n node ids fit, int64 from there; either way the same tree."""
    X = random_data("blobs", 3000, 4, seed=0)
    balls = GranularBallClustering().fit(X).balls_
    assert balls.tree_left.dtype == balls.tree_right.dtype == balls.tree_ball.dtype == np.int32
    assert balls_module.node_id_dtype(2**30 - 1) == np.int32
    assert balls_module.node_id_dtype(2**30) == np.int64
    monkeypatch.setattr(balls_module, "node_id_dtype", lambda n: np.int64)
    wide = GranularBallClustering().fit(X)
    monkeypatch.undo()
    assert wide.balls_.tree_left.dtype == np.int64
    for key in ("tree_left", "tree_right", "tree_ball"):
        np.testing.assert_array_equal(getattr(wide.balls_, key), getattr(balls, key))
    np.testing.assert_array_equal(wide.labels_, GranularBallClustering().fit(X).labels_)
    np.testing.assert_array_equal(wide.predict(X[::7]), GranularBallClustering().fit(X).predict(X[::7]))


def test_row_ids_take_int32_where_they_fit():
    """GranularBalls.order holds int32 row ids below 2**31 rows (the fit's memory), int64 from
    there; a subset's ids (``rows``) by its largest id."""
    X = random_data("normal", 500, 3, seed=0)
    assert GranularBallClustering().fit(X).balls_.order.dtype == np.int32
    assert balls_module.row_id_dtype(2**31 - 1) == np.int32
    assert balls_module.row_id_dtype(2**31) == np.int64
    balls = balls_module.split_into_balls(X[:100], 10, rows=np.arange(2**31, 2**31 + 100))
    assert balls.order.dtype == np.int64 and balls.order.min() == 2**31


@pytest.mark.parametrize("kind,n,d,eta", CASES)
def test_split_does_not_depend_on_the_number_of_workers(kind, n, d, eta):
    X = random_data(kind, n, d, seed=n + d)
    trees = []
    for workers in (1, 2, 5):
        points, order = X.copy(), np.arange(n, dtype=np.int64)
        trees.append(split_tree(points, order, eta, 0, 0, 3, workers=workers) + (points, order))
    for other in trees[1:]:
        for a, b in zip(trees[0], other):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("kind,n,d,eta", CASES)
def test_ball_statistics_match_definitions(kind, n, d, eta, dtype):
    X = random_data(kind, n, d, seed=1, dtype=dtype)
    balls = GranularBallClustering(min_capacity=eta).fit(X).balls_
    tol = 1e-4 if dtype == np.float32 else 1e-10
    for b in range(balls.n_balls):
        c, u = ref.ball_stats(X, balls.members(b))
        np.testing.assert_allclose(balls.centers[b], c, rtol=tol, atol=tol)
        np.testing.assert_allclose(balls.radii[b], u, rtol=tol, atol=tol)
        np.testing.assert_array_equal(balls.points[balls.offsets[b]:balls.offsets[b + 1]],
                                      X[balls.members(b)])
    assert balls.sizes.sum() == n


@pytest.mark.parametrize("merge", ["paper", "extent"])
@pytest.mark.parametrize("kind,n,d,eta", CASES)
def test_merge_matches_reference(kind, n, d, eta, merge):
    X = random_data(kind, n, d, seed=2)
    gbc = GranularBallClustering(min_capacity=eta, merge=merge).fit(X)
    balls = gbc.balls_
    expected = ref.merge(balls.centers, balls.radii, 1.0 if merge == "paper" else (d + 1) / d)
    assert same_partition(balls.ball_labels, expected)
    assert gbc.n_clusters_ == len(set(expected.tolist()))
    for b in range(balls.n_balls):
        assert (gbc.labels_[balls.members(b)] == balls.ball_labels[b]).all()


@pytest.mark.parametrize("scale", [0.5, 1.0, 2.0, 4.0])
@pytest.mark.parametrize("kind,n,d,eta", [("blobs", 4000, 8, 10), ("normal", 3000, 16, 10),
                                          ("duplicates", 2000, 3, 2), ("uniform", 3000, 2, 5)])
def test_merge_of_wide_balls_matches_reference(kind, n, d, eta, scale):
    """Wide balls (many dimensions, scaled radii) make the merge decide whole subtrees at once."""
    balls = GranularBallClustering(min_capacity=eta).fit(random_data(kind, n, d, seed=5)).balls_
    expected = ref.merge(balls.centers, balls.radii, scale)
    assert same_partition(merge_overlapping(balls, scale), expected)


@pytest.mark.parametrize("scale", [1.0, 1.5])
def test_merge_does_not_depend_on_the_number_of_workers(scale):
    balls = GranularBallClustering().fit(random_data("blobs", 3000, 8, seed=6)).balls_
    one = merge_overlapping(balls, scale, workers=1)
    for workers in (2, 3, 7):
        np.testing.assert_array_equal(merge_overlapping(balls, scale, workers=workers), one)


@pytest.mark.parametrize("kind,n,d,eta", CASES + [("blobs", 3000, 2, 10), ("normal", 2000, 8, 5)])
@pytest.mark.parametrize("capacity_mode", ["reject", "freeze"])
@pytest.mark.parametrize("min_cluster_size", [1, 25, 200])
def test_density_merge_matches_reference(kind, n, d, eta, capacity_mode, min_cluster_size):
    balls = GranularBallClustering(min_capacity=eta, capacity_mode=capacity_mode).fit(
        random_data(kind, n, d, seed=7)).balls_
    k = min(balls_module.GRAPH_NEIGHBORS, balls.n_balls - 1)
    listed = nearest_centres(balls, k, eps=balls_module.GRAPH_EPS) if k else None
    expected = ref.density_merge(balls.centers, balls.radii, balls.sizes, eta, min_cluster_size,
                                 k=k, listed=listed)
    got = merge_by_density(balls, eta, min_cluster_size)
    assert same_partition(got, expected)
    assert got[0] == 0 and set(got.tolist()) == set(range(got.max() + 1))


@pytest.mark.parametrize("k", [1, 2, 40])
def test_density_merge_matches_reference_for_any_graph_size(k):
    balls = GranularBallClustering(min_capacity=5).fit(random_data("blobs", 1500, 3, seed=8)).balls_
    expected = ref.density_merge(balls.centers, balls.radii, balls.sizes, 5, 25, k=k)
    assert same_partition(merge_by_density(balls, 5, 25, n_neighbors=k, graph_eps=0.0), expected)


@pytest.mark.parametrize("graph_neighbors,graph_eps", [(1, 0.0), (3, 0.0), (8, 2.0)])
def test_estimator_passes_its_graph_settings_to_the_density_merge(graph_neighbors, graph_eps,
                                                                   monkeypatch):
    X = random_data("blobs", 1500, 3, seed=8)
    asked = []
    def spy(balls, k, workers=None, eps=0.0):
        asked.append((k, eps))
        return nearest_centres(balls, k, workers, eps)
    monkeypatch.setattr(balls_module, "nearest_centres", spy)
    gbc = GranularBallClustering(min_capacity=5, min_cluster_size=25, graph_neighbors=graph_neighbors,
                                 graph_eps=graph_eps).fit(X)
    assert asked == [(graph_neighbors, graph_eps)]
    balls = gbc.balls_
    listed = nearest_centres(balls, graph_neighbors, eps=graph_eps) if graph_eps else None
    expected = ref.density_merge(balls.centers, balls.radii, balls.sizes, 5, 25, k=graph_neighbors,
                                 listed=listed)
    assert same_partition(balls.ball_labels, expected)
    if graph_neighbors == 1:     # a forest of 131 clusters here, had its parts not been joined
        default = GranularBallClustering(min_capacity=5, min_cluster_size=25).fit(X)
        assert gbc.n_clusters_ == default.n_clusters_ == 4


@pytest.mark.parametrize("k,seed,d", [(1, 0, 2), (1, 1, 2), (2, 2, 2), (3, 3, 2), (1, 4, 20), (2, 5, 13)])
@pytest.mark.parametrize("by_axis", [False, True])
def test_the_graphs_parts_are_joined_by_their_nearest_pairs(k, seed, d, by_axis, monkeypatch):
    """balls.joining_edges against reference.bridges: Borůvka's rounds over the parts of a
    k-nearest graph, each part but the largest joined by its nearest pair of centres, found
    in the k-d tree or by the sweeps along the parts' axes (``by_axis``)."""
    monkeypatch.setattr(balls_module, "AXIS_WORK" if by_axis else "AXIS_MAX_PARTS", 10**9 if by_axis else 0)
    rng = np.random.default_rng(seed)
    centers = np.concatenate([rng.normal(size=(60, d)), rng.normal(size=(25, d)) + 40,
                              rng.normal(size=(5, d)) - 30, rng.normal(size=(7, d)) + np.eye(d)[0] * 15])
    core = rng.uniform(0, 0.5, size=len(centers))
    _, idx = ref.nearest_centres(centers, k)
    listed = np.array(idx, dtype=np.int32)
    start, hi = _density.graph_edges(listed)
    weight = _density.edge_weights(start, hi, centers, core, 4)
    lo = np.repeat(np.arange(len(centers)), np.diff(start))
    part = _density.spanning_forest(start, hi, weight)[1]
    ja, jb, jw = balls_module.joining_edges(centers, core, part)
    base = [(int(a), int(b)) for a, b in zip(lo, hi)]
    expected = ref.bridges(ref.nearest_centres(centers, 1)[0], core, base)
    got = {(int(a), int(b)): w for a, b, w in zip(ja, jb, jw)}
    assert list(got) == sorted(expected) and not set(got) & set(base)
    for pair, w in expected.items():
        assert got[pair] == pytest.approx(w, rel=1e-12)
    assert max(ref.parts_of(len(centers), base + list(got))) == 0 and len(expected) >= 2
    assert ja.dtype == jb.dtype == np.int64 and np.all(ja < jb)


@pytest.mark.parametrize("m,d,n_parts,grid", [(300, 2, 7, False), (200, 1, 40, False),
                                               (250, 5, 3, True), (120, 3, 120, True),
                                               (200, 16, 9, False), (150, 12, 6, True)])
@pytest.mark.parametrize("search", ["tree", "axis"])
@pytest.mark.parametrize("joined", [False, True])
def test_each_parts_nearest_pair_against_brute_force(m, d, n_parts, grid, search, joined, monkeypatch):
    """joining_edges' searches against all pairs: per part, the nearest pair of centres to
    another part, the smallest pair (min, max) among equal distances (integer grids, with
    parts drawn at random, tie often and repeat centres across parts; on Gaussian centres the
    parts are slabs of the space, whose nodes the k-d tree skips whole); the skipped part, the
    largest, gets none. ``joined``: the parts asked about are unions of the first ones, as in
    Borůvka's later rounds; "axis" measures pairs of the first parts (``_nearest_by_axis``)."""
    if search == "axis" and n_parts > balls_module.AXIS_MAX_PARTS:
        pytest.skip("the axis search serves up to AXIS_MAX_PARTS parts")
    monkeypatch.setattr(balls_module, "AXIS_WORK", 10**9)   # the sweeps however many pairs they measure
    rng = np.random.default_rng(m + d)
    centers = (rng.integers(0, 4, size=(m, d)) if grid else rng.normal(size=(m, d))).astype(np.float64)
    first = rng.integers(0, n_parts, m)
    first[:n_parts] = np.arange(n_parts)                 # every part holds a centre
    if not grid:                     # parts that are regions of the space, as the graph's are
        first = np.argsort(np.argsort(centers[:, 0]))[:m] * n_parts // m
    part = first // 2 if joined else first               # first parts 0 and 1 joined, ...
    n_parts = int(part.max()) + 1
    skip = int(np.argmax(np.bincount(part)))
    find = balls_module._nearest_in_tree if search == "tree" else balls_module._nearest_by_axis
    best, pair = find(centers, first.astype(np.int64))(part.astype(np.int64), n_parts, skip)
    dist = np.sqrt(((centers[:, None] - centers[None]) ** 2).sum(-1))
    assert best[skip] == np.inf and tuple(pair[skip]) == (-1, -1)
    for p in set(range(n_parts)) - {skip}:
        inside, others = np.flatnonzero(part == p), np.flatnonzero(part != p)
        expected = min((dist[i, j], min(i, j), max(i, j)) for i in inside for j in others)
        assert best[p] == pytest.approx(expected[0], rel=1e-12, abs=1e-12)
        assert tuple(pair[p]) == expected[1:]


def test_parts_that_interleave_are_left_to_the_tree():
    """The sweeps give up past AXIS_WORK measured pairs per ball (two interleaved half circles)
    and answer where the parts lie apart along their axis (two blobs); joining_edges then
    joins the half circles through the tree, as it would have anyway."""
    rng = np.random.default_rng(11)
    t = rng.uniform(0, np.pi, 4000)
    moons = np.concatenate([np.c_[np.cos(t[:2000]), np.sin(t[:2000])],
                            np.c_[1 - np.cos(t[2000:]), 0.5 - np.sin(t[2000:])]])
    blobs = np.concatenate([rng.normal(size=(2000, 2)), rng.normal(size=(2000, 2)) + 30])
    part = np.repeat([0, 1], 2000).astype(np.int64)
    assert balls_module._nearest_by_axis(moons, part)(part, 2, 0) is None
    found = balls_module._nearest_by_axis(blobs, part)(part, 2, 0)
    tree = balls_module._nearest_in_tree(blobs, part)(part, 2, 0)
    assert found is not None and np.array_equal(found[0], tree[0]) and np.array_equal(found[1], tree[1])
    ja, jb, _ = balls_module.joining_edges(moons, np.zeros(4000), part)
    expected = balls_module._nearest_in_tree(moons, part)(part, 2, 0)
    assert ja.tolist() == [expected[1][1, 0]] and jb.tolist() == [expected[1][1, 1]]


@pytest.mark.parametrize("case", ["random", "grid", "tiny axis", "beyond squares"])
def test_the_sweeps_answer_bit_for_bit_as_the_tree(case, monkeypatch):
    """_nearest_by_axis against _nearest_in_tree, exactly: distances bit for bit and pairs,
    over all first parts and over joined ones; with means a subnormal apart (the axis is
    scaled before it is normalised) and with distances past float64's squares (inf, ties
    broken by the smallest pair)."""
    monkeypatch.setattr(balls_module, "AXIS_WORK", 10**9)
    rng = np.random.default_rng(12)
    if case == "tiny axis":
        z, a = -((-0.5 + 1.2502) + 1.5), 2.71e-162
        centers = np.array([[-1, 0], [0.25, 0], [0.75, 0], [-0.5, 0], [1.2502, 0], [1.5, 0],
                            [z, 0], [6 * a, 10], [0, -10]])
        first = np.array([0, 0, 0, 1, 1, 1, 1, 1, 1])
    elif case == "beyond squares":
        centers = np.array([[0.0, 0.0], [1.0, 0.0], [1e155, 0.0], [-1e155, 1.0], [0.0, 1e155]])
        first = np.array([0, 0, 1, 2, 3])
    else:
        m, d = 240, 14
        centers = (rng.integers(0, 3, size=(m, d)).astype(float) if case == "grid"
                   else rng.normal(size=(m, d)) + rng.integers(0, 4, size=(m, 1)) * 3.0)
        first = rng.integers(0, 9, m)
        first[:9] = np.arange(9)
        first = np.unique(first, return_inverse=True)[1]
    first = first.astype(np.int64)
    for part in (first, first // 2):
        n_parts = int(part.max()) + 1
        skip = int(np.argmax(np.bincount(part)))
        tree = balls_module._nearest_in_tree(centers, first)(part, n_parts, skip)
        axis = balls_module._nearest_by_axis(centers, first)(part, n_parts, skip)
        assert np.array_equal(tree[1], axis[1])
        assert tree[0].tobytes() == axis[0].tobytes()


def _random_graph(m, n_edges, seed, ties):
    """A random graph in graph_edges' layout (lo groups, hi > lo ascending within a group), its
    weights drawn from a few values when ``ties``."""
    rng = np.random.default_rng(seed)
    pairs = sorted({tuple(sorted(p)) for p in rng.integers(0, m, size=(n_edges, 2)) if p[0] != p[1]})
    lo = np.array([a for a, _ in pairs], dtype=np.int64)
    hi = np.array([b for _, b in pairs], dtype=np.int32)
    start = np.concatenate([[0], np.cumsum(np.bincount(lo, minlength=m))]).astype(np.int64)
    weight = rng.integers(0, 4, len(pairs)).astype(float) if ties else rng.uniform(size=len(pairs))
    return start, lo, hi, weight


@pytest.mark.parametrize("m,n_edges,seed", [(1, 0, 0), (7, 0, 1), (40, 25, 2), (300, 280, 3),
                                             (300, 1500, 4), (2000, 1900, 5), (2000, 12000, 6)])
@pytest.mark.parametrize("ties", [False, True])
def test_spanning_forest_is_kruskals(m, n_edges, seed, ties):
    """_density.spanning_forest (Borůvka) against Kruskal's forest over (weight, lo, hi) in
    plain Python, with many equal weights and graphs in several parts; its parts against
    scipy's connected_components, numbered in the order of their smallest ball."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    start, lo, hi, weight = _random_graph(m, n_edges, seed, ties)
    up = list(range(m))

    def top(i):
        while up[i] != i:
            i = up[i]
        return i

    expected = []
    for t in sorted(range(len(hi)), key=lambda t: (weight[t], lo[t], hi[t])):
        a, b = top(lo[t]), top(hi[t])
        if a != b:
            up[max(a, b)] = min(a, b)
            expected.append(t)
    forest, part = _density.spanning_forest(start, hi, weight)
    np.testing.assert_array_equal(forest, sorted(expected))
    n_parts, parts = connected_components(csr_matrix((np.ones(len(hi)), hi, start), shape=(m, m)),
                                          directed=False)
    assert m - len(forest) == n_parts
    np.testing.assert_array_equal(part, parts)
    np.testing.assert_array_equal(_density.edge_lo(start, forest), lo[forest])


def test_a_connected_graph_needs_no_joining_edge():
    balls = GranularBallClustering(min_capacity=5).fit(random_data("normal", 1500, 3, seed=8)).balls_
    start, hi = _density.graph_edges(nearest_centres(balls, 8))
    forest, part = _density.spanning_forest(start, hi, np.ones(hi.shape[0]))
    assert len(forest) == balls.n_balls - 1 and not part.any()
    assert all(len(a) == 0 for a in balls_module.joining_edges(balls.centers, np.zeros(balls.n_balls), part))


@pytest.mark.parametrize("d", [1, 3, 4, 5, 8, 13])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_center_distance_is_the_one_each_search_ranks_by(d, dtype):
    """_density.center_distance bit for bit as each search measures the pairs it lists (so that
    a graph's weights are the distances it ranked): 4 lanes as scipy's cKDTree returns them, 1
    lane as the block search's ``_knn._sq_dist``; within rounding of np.linalg.norm either way;
    float32 centres measured in float64."""
    from scipy.spatial import cKDTree

    from granular_ball import _knn

    rng = np.random.default_rng(d)
    centers = (rng.normal(size=(3000, d)) * 10.0 ** rng.integers(-3, 4)).astype(dtype)
    dist, idx = cKDTree(centers).query(centers, 6, eps=0.5)
    c64 = centers.astype(np.float64)
    exact = np.linalg.norm(c64[:, None] - c64[idx], axis=2)
    for lanes in (4, 1):
        got = np.array([[_density.center_distance(centers, i, j, lanes) for j in row]
                        for i, row in enumerate(idx)])
        if lanes == 4:
            assert got.tobytes() == dist.tobytes()
        else:
            blocks = np.array([[np.sqrt(_knn._sq_dist(c64, i, c64, j)) for j in row]
                               for i, row in enumerate(idx)])
            assert got.tobytes() == blocks.tobytes()
        np.testing.assert_allclose(got, exact, rtol=1e-14)


@pytest.mark.parametrize("kind,n,d,eta", [("blobs", 4000, 8, 3), ("duplicates", 900, 3, 2),
                                          ("normal", 1500, 16, 3), ("uniform", 9, 1, 1)])
@pytest.mark.parametrize("blocks", [False, True])
@pytest.mark.parametrize("eps", [0.5, 2.0])
def test_approximate_neighbours_are_within_their_factor(kind, n, d, eta, blocks, eps, monkeypatch):
    """eps > 0: the listed centres are other balls, and the r-th listed one's distance is at
    most (1 + eps) times the exact r-th one, in cKDTree and in the block search."""
    if blocks:
        monkeypatch.setattr(balls_module, "BLOCK_SEARCH_FEATURES", 1)
        monkeypatch.setattr(balls_module, "BLOCK_SIZE", 7)
    balls = GranularBallClustering(min_capacity=eta).fit(random_data(kind, n, d, seed=9)).balls_
    k = min(8, balls.n_balls - 1)
    idx = nearest_centres(balls, k, eps=eps)
    all_dist, _ = ref.nearest_centres(balls.centers, k)
    exact = np.sort(all_dist + np.diag(np.full(balls.n_balls, np.inf)), axis=1)[:, :k]
    for i in range(balls.n_balls):
        assert i not in idx[i] and len(set(idx[i].tolist())) == k
        assert np.all(all_dist[i, idx[i]] <= (1 + eps) * exact[i] + 1e-12)


def _graph_edges_reference(idx, centers, core):
    """The balls' graph from its definition: j among i's k listed balls, each
    pair once as (lo, hi), weighing max(|c_lo - c_hi|, core_lo, core_hi), in (lo, hi) order."""
    weight = {}
    for i in range(idx.shape[0]):
        for j in idx[i].tolist():
            pair = (min(i, j), max(i, j))
            weight[pair] = max(np.linalg.norm(centers[i] - centers[j]), core[i], core[j])
    pairs = sorted(weight)
    start = np.searchsorted([lo for lo, _ in pairs], np.arange(idx.shape[0] + 1))
    return start, np.array([hi for _, hi in pairs]), np.array([weight[p] for p in pairs])


@pytest.mark.parametrize("kind,n,d,eta", [c for c in CASES if c[1] > c[3]])
@pytest.mark.parametrize("k", [1, 4, 15])
def test_graph_edges_match_their_definition(kind, n, d, eta, k):
    balls = GranularBallClustering(min_capacity=eta).fit(random_data(kind, n, d, seed=10)).balls_
    k = min(k, balls.n_balls - 1)
    idx = nearest_centres(balls, k)
    lanes = balls_module.distance_lanes(balls)
    core = _density.core_distances(idx, balls.centers, balls.sizes, balls.radii, eta, lanes)
    start, hi, weight = _graph_edges_reference(idx, balls.centers, core)
    got_start, got_hi = _density.graph_edges(idx)
    np.testing.assert_array_equal(got_start, start)
    np.testing.assert_array_equal(got_hi, hi)
    np.testing.assert_allclose(_density.edge_weights(got_start, got_hi, balls.centers, core, lanes), weight,
                               rtol=1e-14)


def test_centres_queried_in_slices_match_one_query(monkeypatch):
    balls = GranularBallClustering(min_capacity=3).fit(random_data("duplicates", 900, 3, seed=11)).balls_
    whole = nearest_centres(balls, 6)
    monkeypatch.setattr(balls_module, "QUERY_ROWS", 7)
    np.testing.assert_array_equal(nearest_centres(balls, 6), whole)
    assert whole.dtype == np.int32


@pytest.mark.parametrize("kind,n,d,eta", CASES)
def test_tree_holds_its_leaves_last_in_ball_order(kind, n, d, eta):
    balls = GranularBallClustering(min_capacity=eta).fit(random_data(kind, n, d, seed=12)).balls_
    t, m = balls.tree_left.shape[0], balls.n_balls
    np.testing.assert_array_equal(balls.tree_ball, np.r_[np.full(t - m, -1), np.arange(m)])
    inner = np.flatnonzero(balls.tree_left >= 0)
    assert np.all(balls.tree_left[inner] > inner) and np.all(balls.tree_right[inner] > inner)
    assert np.all(balls.tree_left[t - m:] < 0)
    children = np.sort(np.r_[balls.tree_left[inner], balls.tree_right[inner]])
    np.testing.assert_array_equal(children, np.arange(1, t))      # each node but the root once
    for b in (balls, pickle.loads(pickle.dumps(balls))):
        assert np.shares_memory(b.centers, b.tree_center)
        np.testing.assert_array_equal(b.centers, balls.tree_center[t - m:])
        np.testing.assert_allclose(b.centers, [X.mean(axis=0) for X in np.split(b.points, b.offsets[1:-1])])


@pytest.mark.parametrize("kind,n,d,eta", [c for c in CASES if c[1] > c[3]]    # more than one ball
                         + [("normal", 1500, 16, 3), ("duplicates", 400, 12, 2)])
@pytest.mark.parametrize("block_size", [1, 7, 512])
@pytest.mark.parametrize("k", [1, 15])
def test_block_search_matches_brute_force(kind, n, d, eta, block_size, k, monkeypatch):
    monkeypatch.setattr(balls_module, "BLOCK_SEARCH_FEATURES", 1)
    monkeypatch.setattr(balls_module, "BLOCK_SIZE", block_size)
    balls = GranularBallClustering(min_capacity=eta).fit(random_data(kind, n, d, seed=9)).balls_
    k = min(k, balls.n_balls - 1)
    idx = nearest_centres(balls, k, workers=3)
    _, nbrs = ref.nearest_centres(balls.centers, k)
    np.testing.assert_array_equal(idx, np.array(nbrs))
    np.testing.assert_array_equal(nearest_centres(balls, k, workers=1), idx)


@pytest.mark.parametrize("kind,n,d", [("normal", 500, 3), ("duplicates", 300, 2), ("uniform", 9, 1),
                                      ("blobs", 2000, 8)])
@pytest.mark.parametrize("leaf_size", [1, 2, 5, 32])
def test_ratio_tree_boxes_and_radii_hold_their_centres(kind, n, d, leaf_size):
    rng = np.random.default_rng(13)
    centers = random_data(kind, n, d, seed=13)
    radii = rng.uniform(size=n) * (rng.uniform(size=n) > 0.2)      # a fifth are 0
    left, right, lo, hi, box_min, box_max, max_u, ball, center, radius, block = _kdtree.build(
        centers, radii, leaf_size, _kdtree.node_count(n, leaf_size))
    np.testing.assert_array_equal(np.sort(ball), np.arange(n))
    np.testing.assert_array_equal(center, centers[ball])
    np.testing.assert_array_equal(radius, radii[ball])
    inner = np.flatnonzero(left >= 0)
    assert np.all(left[inner] > inner) and np.all(right[inner] > inner)
    np.testing.assert_array_equal(np.sort(np.r_[left[inner], right[inner]]), np.arange(1, len(left)))
    np.testing.assert_array_equal(lo[left[inner]], lo[inner])
    np.testing.assert_array_equal(hi[left[inner]], lo[right[inner]])
    np.testing.assert_array_equal(hi[right[inner]], hi[inner])
    leaves = np.flatnonzero(left < 0)
    assert np.all(hi[leaves] - lo[leaves] <= leaf_size)
    assert n <= leaf_size or np.all(hi[leaves] - lo[leaves] >= leaf_size // 2)
    for t in leaves:              # each leaf's centres, coordinate by coordinate
        np.testing.assert_array_equal(block[lo[t] * d:hi[t] * d], center[lo[t]:hi[t]].T.ravel())
    for t in range(len(left)):
        np.testing.assert_array_equal(box_min[t], center[lo[t]:hi[t]].min(axis=0))
        np.testing.assert_array_equal(box_max[t], center[lo[t]:hi[t]].max(axis=0))
        assert max_u[t] == radius[lo[t]:hi[t]].max()
    for t in inner:               # the cut is at the median of the widest coordinate
        dim = np.argmax(box_max[t] - box_min[t])
        a, b = left[t], right[t]
        assert center[lo[a]:hi[a], dim].max() <= center[lo[b]:hi[b], dim].min()
        assert hi[a] - lo[a] == (hi[t] - lo[t]) // 2


def test_k_d_tree_box_distance_is_the_distance_to_the_box():
    rng = np.random.default_rng(14)
    box_min = rng.normal(size=(50, 3))
    box_max = box_min + rng.uniform(size=(50, 3)) * (rng.uniform(size=(50, 3)) > 0.3)
    for q in rng.normal(size=(40, 3)) * 2:
        expected = np.linalg.norm(q - np.clip(q, box_min, box_max), axis=1)
        got = [_tree._box_distance(q, box_min, box_max, t) for t in range(50)]
        np.testing.assert_allclose(got, expected, rtol=1e-14, atol=0)


def _nearest_ratio_balls(tree, Q, shrink):
    """``_kdtree.nearest_ratio_ball`` for each row of Q, with buffers sized from the tree."""
    depth = int(_tree.tree_depth(tree[0], tree[1])) + 1
    stack, keys, s = np.empty(depth, np.int64), np.empty(depth), np.empty(_kdtree.leaf_capacity(tree))
    return np.array([_kdtree.nearest_ratio_ball(q, tree, stack, keys, s, shrink) for q in Q])


@pytest.mark.parametrize("leaf_size", [1, 2, 5, 64])
def test_ratio_search_breaks_ties_to_the_smallest_ball(leaf_size):
    # Centres on a shuffled integer grid, equal radii: a query at a half-integer point is at
    # the same ratio from 2 or 4 centres, exactly.
    rng = np.random.default_rng(15)
    grid = np.stack(np.meshgrid(np.arange(7.0), np.arange(6.0)), axis=-1).reshape(-1, 2)
    centers = np.ascontiguousarray(grid[rng.permutation(len(grid))])
    radii = np.where(rng.uniform(size=len(grid)) < 0.15, 0.0, 1.0)
    tree = _kdtree.build(centers, radii, leaf_size, _kdtree.node_count(len(grid), leaf_size))
    Q = np.r_[np.stack(np.meshgrid(np.arange(-0.5, 7), np.arange(-0.5, 6)), -1).reshape(-1, 2),
              centers[:10]]
    np.testing.assert_array_equal(_nearest_ratio_balls(tree, Q, 1.0), ref.assign(Q, centers, radii))
    zero = np.zeros_like(radii)                     # every ratio inf off the centres
    tree = _kdtree.build(centers, zero, leaf_size, _kdtree.node_count(len(grid), leaf_size))
    np.testing.assert_array_equal(_nearest_ratio_balls(tree, Q, 1.0), ref.assign(Q, centers, zero))


def _tree_search(centers, radii, leaf_size, Q, shrink):
    """The kernel's and the plain search's answers over the tree of ``centers`` and ``radii``."""
    tree = _kdtree.build(centers, radii, leaf_size, _kdtree.node_count(len(centers), leaf_size))
    return (_nearest_ratio_balls(tree, Q, shrink),
            np.array([ref.ratio_tree_search(q, tree, shrink) for q in Q]))


@pytest.mark.parametrize("centers,radii,eps", [
    ([1.0, -2.0], [1.0, 2.0 / ((2.0 / 3.0) * (1 + 3e-10))], 0.5),    # bound just past shrink * best
    ([1e-150, -2e-150], [1e-150, 2.5e-150], 0.5),                    # squares below the normal range
    ([1.0, -4.0], [1.0, 8.0], 1e200),                                # shrink * best below the normal range
])
def test_approximate_search_skips_what_its_ratio_bound_skips(centers, radii, eps):
    """Two balls, one per leaf, a query at 0: the second ball's bound is within a hair of, or
    too small to square against, shrink times the first's ratio; the node is skipped exactly
    when the ratio bound says so, and the answer is the first ball."""
    got, expected = _tree_search(np.array(centers)[:, None], np.array(radii), 1, np.zeros((1, 1)),
                                 1.0 / (1.0 + eps))
    assert expected[0] == 0
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("kind,n,d", [("normal", 300, 1), ("blobs", 400, 2), ("duplicates", 200, 5),
                                      ("uniform", 250, 3)])
@pytest.mark.parametrize("scale", [1.0, 1e-150, 1e150])
@pytest.mark.parametrize("leaf_size", [1, 4, 32])
def test_ratio_search_is_its_specification(kind, n, d, scale, leaf_size):
    """The kernel's answers, exact and approximate, are the plain search's (``ref``) at every
    scale, the squares of 1e-150 and 1e150 included, with zero radii, for queries on centres,
    a rounding step off them and elsewhere; exact ones are Eq. 16's brute-force answers."""
    rng = np.random.default_rng(23)
    centers = np.ascontiguousarray(random_data(kind, n, d, seed=23) * scale)
    radii = rng.uniform(0.05, 1.0, size=n) * (rng.uniform(size=n) > 0.2) * scale
    Q = np.vstack([random_data(kind, 60, d, seed=24) * 1.3 * scale, centers[:20],
                   np.nextafter(centers[20:30], np.inf), np.nextafter(centers[30:40], -np.inf)])
    for eps in (0.0, 0.1, 0.5, 2.0, 1e200):
        got, expected = _tree_search(centers, radii, leaf_size, Q, 1.0 / (1.0 + eps))
        np.testing.assert_array_equal(got, expected)
        if eps == 0.0:
            np.testing.assert_array_equal(got, ref.assign(Q, centers, radii))


@pytest.mark.parametrize("kind,n,d,eta", CASES)
@pytest.mark.parametrize("leaf_size", [1, 3, 32, 256])
def test_assignment_matches_reference(kind, n, d, eta, leaf_size, monkeypatch):
    monkeypatch.setattr(balls_module, "ratio_leaf_size", lambda d: leaf_size)
    X = random_data(kind, n, d, seed=3)
    gbc = GranularBallClustering(min_capacity=eta).fit(X)
    balls = gbc.balls_
    Q = random_data(kind, 200, d, seed=4) * 1.5
    Q[:20] = X[np.arange(20) % n]                                    # training rows
    Q[20:30] = balls.centers[np.arange(10) % balls.n_balls]          # ball centres
    expected = ref.assign(Q, balls.centers, balls.radii)
    np.testing.assert_array_equal(gbc.predict_ball(Q), expected)
    np.testing.assert_array_equal(gbc.predict(Q), balls.ball_labels[expected])
    np.testing.assert_array_equal(gbc.predict_ball(Q.astype(np.float32)),
                                  ref.assign(Q.astype(np.float32), balls.centers, balls.radii))


@pytest.mark.parametrize("d", [3, 6])
def test_assignment_in_leaf_order_answers_each_row_as_alone(d):
    """From ORDERED_FROM_FEATURES features on, assign_balls searches its rows grouped by their
    tree leaf: over 10,000 queries (two threads' ranges) the answers are the reference's, and
    those of the same rows reversed and one by one."""
    assert d >= _assign.ORDERED_FROM_FEATURES
    X = random_data("blobs", 6000, d, seed=21)
    gbc = GranularBallClustering().fit(X)
    balls = gbc.balls_
    Q = np.vstack([random_data("blobs", 9000, d, seed=22) * 1.2, X[:1000]])
    got = gbc.predict_ball(Q)
    np.testing.assert_array_equal(got, ref.assign(Q, balls.centers, balls.radii))
    np.testing.assert_array_equal(gbc.predict_ball(Q[::-1]), got[::-1])
    np.testing.assert_array_equal([gbc.predict_ball(Q[i:i + 1])[0] for i in range(0, len(Q), 97)],
                                  got[::97])
    many = np.tile(Q, (15, 1))                 # several ORDER_BLOCK blocks in each thread's range
    assert len(many) > 2 * _assign.ORDER_BLOCK
    np.testing.assert_array_equal(gbc.predict_ball(many), np.tile(got, 15))


@pytest.mark.parametrize("kind,n,d,eta", CASES)
@pytest.mark.parametrize("eps", [0.1, 0.5, 2.0])
def test_approximate_assignment_is_within_its_factor(kind, n, d, eta, eps):
    """predict_eps: the ball found has a ratio at most (1 + eps) times the smallest (or, where
    every ratio is inf, a centre at most 1 + eps times as far as the nearest); eps = 0 is the
    exact search."""
    X = random_data(kind, n, d, seed=3)
    exact = GranularBallClustering(min_capacity=eta).fit(X)
    approx = GranularBallClustering(min_capacity=eta, predict_eps=eps).fit(X)
    np.testing.assert_array_equal(approx.labels_, exact.labels_)     # every row weighs 1
    balls = exact.balls_
    Q = np.vstack([random_data(kind, 200, d, seed=4) * 1.5, X[:20]])
    for rows in (Q, Q.astype(np.float32)):
        got = approx.predict_ball(rows)
        ratio, dist = ref.ratios(rows, balls.centers, balls.radii)
        best, found = ratio.min(axis=1), ratio[np.arange(len(got)), got]
        finite = np.isfinite(best)
        assert (found[finite] <= best[finite] * (1 + eps) * (1 + 1e-12) + 1e-300).all()
        near, found_d = dist.min(axis=1), dist[np.arange(len(got)), got]
        assert (found_d[~finite] <= near[~finite] * (1 + eps) * (1 + 1e-12)).all()
        np.testing.assert_array_equal(approx.predict(rows), balls.ball_labels[got])
    np.testing.assert_array_equal(GranularBallClustering(min_capacity=eta, predict_eps=0.0)
                                  .fit(X).predict_ball(Q), ref.assign(Q, balls.centers, balls.radii))


def test_assignment_with_zero_radius_balls():
    # Every ball holds identical rows, so all radii are 0: a query on a centre takes that
    # ball, any other query the nearest centre.
    X = np.repeat(np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]), 5, axis=0)
    gbc = GranularBallClustering(min_capacity=2).fit(X)
    assert np.all(gbc.balls_.radii == 0)
    Q = np.array([[0.0, 0.0], [9.0, 1.0], [1.0, 8.0], [10.0, 0.0]])
    expected = ref.assign(Q, gbc.balls_.centers, gbc.balls_.radii)
    np.testing.assert_array_equal(gbc.predict_ball(Q), expected)
    centers = gbc.balls_.centers[gbc.predict_ball(Q)]
    np.testing.assert_array_equal(centers, [[0, 0], [10, 0], [0, 10], [10, 0]])


SCOPE_NAMES = ["ball", "cluster", "global", "ball_or_global"]


def _extents(balls, X):
    """Each ball's largest distance of one of its rows to its centre, from the rows."""
    return np.array([np.linalg.norm(X[balls.members(b)] - balls.centers[b], axis=1).max()
                     for b in range(balls.n_balls)])


@pytest.mark.parametrize("scope", SCOPE_NAMES)
@pytest.mark.parametrize("k", [1, 5, 17])
@pytest.mark.parametrize("kind,n,d,eta", CASES[:6])
def test_kneighbors_match_brute_force(kind, n, d, eta, k, scope):
    X = random_data(kind, n, d, seed=5)
    Q = np.vstack([random_data(kind, 60, d, seed=6), X[::7]])   # training rows too: within their balls
    gbc = GranularBallClustering(min_capacity=eta).fit(X)
    qb = gbc.predict_ball(Q)
    ball_of_row = np.empty(n, dtype=np.int64)
    for b in range(gbc.balls_.n_balls):
        ball_of_row[gbc.balls_.members(b)] = b
    exp_d, exp_i = ref.kneighbors(Q, X, ball_of_row, gbc.labels_, qb,
                                  gbc.balls_.ball_labels[qb], k, scope,
                                  gbc.balls_.centers, _extents(gbc.balls_, X))
    dist, idx = gbc.kneighbors(Q, n_neighbors=k, scope=scope)
    np.testing.assert_allclose(dist, exp_d, rtol=1e-10, atol=1e-12)
    if kind != "duplicates":  # with duplicate rows, equal distances may come in any order
        np.testing.assert_array_equal(idx, exp_i)
    np.testing.assert_allclose(np.linalg.norm(X[idx] - Q[:, None, :], axis=2), dist, atol=1e-10)


@pytest.mark.parametrize("scope", SCOPE_NAMES)
def test_queries_in_threads_match_queries_in_one_thread(scope):
    """Large inputs run in threads over row ranges (_parallel.run_rows); small ones in one
    thread. Row by row in small slices must give the same answers."""
    X = random_data("blobs", 3000, 4, seed=8)
    Q = random_data("blobs", 9000, 4, seed=9) * 1.2
    gbc = GranularBallClustering().fit(X)
    whole_ball = gbc.predict_ball(Q)
    whole_d, whole_i = gbc.kneighbors(Q, 3, scope=scope)
    parts = [slice(start, start + 500) for start in range(0, len(Q), 500)]
    np.testing.assert_array_equal(whole_ball, np.concatenate([gbc.predict_ball(Q[p]) for p in parts]))
    sliced = [gbc.kneighbors(Q[p], 3, scope=scope) for p in parts]
    np.testing.assert_array_equal(whole_d, np.concatenate([d for d, _ in sliced]))
    np.testing.assert_array_equal(whole_i, np.concatenate([i for _, i in sliced]))


def test_ball_or_global_searches_the_ball_inside_it_and_all_rows_outside():
    """Two blobs far apart, one dense, one wide: a query just outside the dense blob's balls
    has Eq. 16 send it to a wide ball (the smallest ratio) whose rows are farther than the
    dense blob's; "ball_or_global" gives it the nearest rows anywhere, and a ball's centre
    (ratio 0, within the ball) that ball's rows, as "ball" does."""
    rng = np.random.default_rng(3)
    X = np.vstack([rng.normal(0.0, 0.05, (200, 2)), rng.normal([20.0, 0.0], 2.0, (200, 2))])
    gbc = GranularBallClustering(min_capacity=10).fit(X)
    b = gbc.balls_
    inside = np.ascontiguousarray(b.centers[:5])
    out = np.array([[1.2, 0.0], [0.0, -1.5]])
    qb = gbc.predict_ball(out)
    assert np.all(np.linalg.norm(out - b.centers[qb], axis=1) > _extents(b, X)[qb])
    for q, (ball_d, _), (all_d, all_i), (got_d, got_i) in zip(
            out, [gbc.kneighbors(out[i:i + 1], 5, scope="ball") for i in range(2)],
            [gbc.kneighbors(out[i:i + 1], 5, scope="global") for i in range(2)],
            [gbc.kneighbors(out[i:i + 1], 5, scope="ball_or_global") for i in range(2)]):
        np.testing.assert_array_equal(got_i, all_i)
        np.testing.assert_array_equal(got_d, all_d)
        assert ball_d[0, 0] > all_d[0, 0]      # the ratio's ball is not where the nearest rows are
    q_in = np.vstack([inside, out])
    ball = gbc.kneighbors(inside, 5, scope="ball")
    mixed = gbc.kneighbors(q_in, 5, scope="ball_or_global")
    np.testing.assert_array_equal(mixed[1][:5], ball[1])
    np.testing.assert_array_equal(mixed[1][5:], gbc.kneighbors(out, 5, scope="global")[1])


@pytest.mark.parametrize("d", [2, 8, 40])
def test_ball_or_global_keeps_every_row_within_the_ball_that_holds_it(d):
    """A training row that Eq. 16 sends to its own ball lies within that ball's extent, the
    farthest row included, whose distance summed in another order may round above the extent:
    "ball_or_global" answers it as "ball" does. Repeated rows put many rows at the extent."""
    rng = np.random.default_rng(d)
    X = np.vstack([rng.normal(size=(1500, d)), np.repeat(rng.normal(size=(25, d)), 20, axis=0)])
    gbc = GranularBallClustering(min_capacity=10).fit(X)
    ball_of_row = np.empty(len(X), dtype=np.int64)
    for b in range(gbc.balls_.n_balls):
        ball_of_row[gbc.balls_.members(b)] = b
    own = np.flatnonzero(gbc.predict_ball(X) == ball_of_row)
    assert len(own) > len(X) // 2
    Q = X[own]
    np.testing.assert_array_equal(gbc.kneighbors(Q, 5, scope="ball_or_global")[1],
                                  gbc.kneighbors(Q, 5, scope="ball")[1])


def test_similarity_weights_match_eq1():
    rng = np.random.default_rng(7)
    for k in (1, 2, 5):
        D = rng.uniform(size=(30, k))
        D[0] = 0.0
        if k > 1:
            D[1, 0] = 0.0
        np.testing.assert_allclose(similarity_weights(D), ref.weights(D))
        np.testing.assert_allclose(similarity_weights(D).sum(axis=1), 1.0)


@pytest.mark.parametrize("scope", SCOPE_NAMES)
def test_regression_matches_brute_force(scope):
    X = random_data("blobs", 400, 3, seed=8)
    Y = np.c_[np.sin(X[:, 0]), X.sum(axis=1)]
    Q = random_data("blobs", 50, 3, seed=9)
    reg = GranularBallRegressor(n_neighbors=5, scope=scope, min_capacity=10).fit(X, Y)
    gbc = reg.clusterer_
    qb = gbc.predict_ball(Q)
    ball_of_row = np.empty(400, dtype=np.int64)
    for b in range(gbc.balls_.n_balls):
        ball_of_row[gbc.balls_.members(b)] = b
    dist, idx = ref.kneighbors(Q, X, ball_of_row, gbc.labels_, qb, gbc.balls_.ball_labels[qb], 5, scope,
                               gbc.balls_.centers, _extents(gbc.balls_, X))
    expected = np.einsum("qk,qko->qo", ref.weights(dist), Y[idx])
    np.testing.assert_allclose(reg.predict(Q), expected, rtol=1e-10)
    np.testing.assert_array_equal(reg.predict(np.ascontiguousarray(Q), check_input=False), reg.predict(Q))
    reg1 = GranularBallRegressor(n_neighbors=5, scope=scope).fit(X, Y[:, 1])
    np.testing.assert_allclose(reg1.predict(Q), expected[:, 1], rtol=1e-10)


def test_disjoint_set_gives_connected_components_rooted_at_their_smallest_element():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from granular_ball._disjoint_set import find, root, union

    rng = np.random.default_rng(0)
    n = 200
    pairs = rng.integers(0, n, size=(150, 2))
    parent = np.arange(n)
    for a, b in pairs:
        union(parent, a, b)
    _, comp = connected_components(coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)),
                                   directed=False)
    roots = np.array([root(parent, i) for i in range(n)])
    assert same_partition(roots, comp)
    for r in np.unique(roots):
        assert r == np.flatnonzero(roots == r).min()
    np.testing.assert_array_equal([find(parent, i) for i in range(n)], roots)
    assert all(parent[i] == roots[i] for i in range(n))      # find compressed every path


@pytest.mark.parametrize("n", [0, 1, 2, 3, 17, 1000])
def test_argsort_kernel_is_numpys_stable_argsort(n):
    """``_tree._argsort`` (the heap sort that row_runs uses) against np.argsort(kind="stable"),
    on keys with many ties and on the extremes of uint64, sorting a prefix of the buffer."""
    from granular_ball import _tree

    rng = np.random.default_rng(n)
    for keys in (rng.integers(0, 5, n + 3).astype(np.uint64),
                 rng.integers(0, np.iinfo(np.uint64).max, n + 3, dtype=np.uint64, endpoint=True),
                 np.full(n + 3, np.iinfo(np.uint64).max, dtype=np.uint64)):
        np.testing.assert_array_equal(_tree._argsort(keys, n), np.argsort(keys[:n], kind="stable"))


def test_a_query_of_the_centres_drops_each_ball_itself():
    """_density.others: the first k entries other than the queried ball, wherever a coinciding
    centre puts it (first, later, or pushed out of the k + 1 found)."""
    found = np.array([[5, 1, 2], [0, 6, 3], [8, 9, 4]], dtype=np.int32)   # balls 5, 6, 7
    out = np.empty((3, 2), dtype=np.int32)
    _density.others(found, 5, out)
    np.testing.assert_array_equal(out, [[1, 2], [0, 3], [8, 9]])
