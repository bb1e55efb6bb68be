"""DaskGranularBallClustering on a real distributed.LocalCluster (2 worker processes) that the
tests start and stop."""

import subprocess
import sys

import numpy as np
import pytest

da = pytest.importorskip("dask.array")
distributed = pytest.importorskip("distributed")
from sklearn.datasets import make_blobs
from sklearn.metrics import adjusted_rand_score

from granular_ball import GranularBallClustering
from granular_ball.dask import DaskGranularBallClustering

X, Y = make_blobs(12_000, centers=5, n_features=3, cluster_std=0.7, center_box=(-20, 20),
                  random_state=0)


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        yield client


def test_one_block_is_the_in_memory_fit(client):
    model = DaskGranularBallClustering().fit(da.from_array(X, chunks=(len(X), 3)))
    fit = GranularBallClustering().fit(X)
    np.testing.assert_array_equal(model.balls_.centers, fit.balls_.centers)
    np.testing.assert_array_equal(model.balls_.masses, fit.balls_.masses)
    assert isinstance(model.labels_, da.Array)
    np.testing.assert_array_equal(model.labels_.compute(), fit.predict(X))
    assert model.n_clusters_ == fit.n_clusters_ and model.min_cluster_size_ == fit.min_cluster_size_


@pytest.mark.parametrize("chunks", [(3000, 3), ((2500, 5000, 4500), 3), (4000, (1, 2))])
def test_blocks_cluster_as_the_in_memory_fit(client, chunks):
    model = DaskGranularBallClustering().fit(da.from_array(X, chunks=chunks))
    labels = model.labels_.compute()
    fit = GranularBallClustering().fit(X)
    assert adjusted_rand_score(labels, fit.labels_) > 0.99
    assert adjusted_rand_score(labels, Y) > 0.99
    assert model.balls_.masses.sum() == len(X)
    lazy = model.predict(da.from_array(X[:500], chunks=100))
    assert isinstance(lazy, da.Array)
    np.testing.assert_array_equal(lazy.compute(), model.predict(X[:500]))


def test_weights_in_blocks(client):
    w = np.random.default_rng(0).integers(0, 3, len(X))
    model = DaskGranularBallClustering().fit(da.from_array(X, chunks=(len(X), 3)),
                                             sample_weight=da.from_array(w, chunks=4000))
    fit = GranularBallClustering().fit(X, sample_weight=w)
    np.testing.assert_array_equal(model.balls_.masses, fit.balls_.masses)
    np.testing.assert_array_equal(model.labels_.compute()[w > 0], fit.predict(X[w > 0]))
    blocks = DaskGranularBallClustering().fit(da.from_array(X, chunks=(3000, 3)),
                                              sample_weight=da.from_array(w, chunks=3000))
    assert blocks.balls_.masses.sum() == w.sum()


def test_float32_blocks_and_the_same_result_twice(client):
    X32 = da.from_array(X.astype(np.float32), chunks=(4000, 3))
    a = DaskGranularBallClustering().fit(X32)
    b = DaskGranularBallClustering().fit(X32)
    np.testing.assert_array_equal(a.labels_.compute(), b.labels_.compute())
    assert adjusted_rand_score(a.labels_.compute(), Y) > 0.99


def test_max_balls_bounds_the_merged_balls(client):
    dX = da.from_array(X, chunks=(3000, 3))
    full = DaskGranularBallClustering().fit(dX)
    for max_balls in (400, 1000):
        model = DaskGranularBallClustering(max_balls=max_balls).fit(dX)
        assert model.balls_.n_balls <= max_balls < full.balls_.n_balls
        assert model.balls_.masses.sum() == len(X)
        labels = model.labels_.compute()
        assert adjusted_rand_score(labels, full.labels_.compute()) > 0.99
        assert adjusted_rand_score(labels, Y) > 0.99
    for roomy_bound in (None, 2 * full.balls_.n_balls):       # above every block's balls
        roomy = DaskGranularBallClustering(max_balls=roomy_bound).fit(dX)
        np.testing.assert_array_equal(roomy.balls_.centers, full.balls_.centers)
        np.testing.assert_array_equal(roomy.labels_.compute(), full.labels_.compute())
    assert DaskGranularBallClustering(max_balls=3).fit(dX).balls_.n_balls == 4   # one per block
    w = np.random.default_rng(1).integers(0, 3, len(X)).astype(float)
    w[:3000] = 0.0                                                # a block of no weight
    weighted = DaskGranularBallClustering(max_balls=400).fit(dX, sample_weight=da.from_array(w, chunks=3000))
    assert weighted.balls_.n_balls <= 400 and weighted.balls_.masses.sum() == w.sum()
    assert adjusted_rand_score(weighted.labels_.compute()[w > 0], Y[w > 0]) > 0.99


def test_bad_input_is_refused_by_name(client):
    dX = da.from_array(X, chunks=(4000, 3))
    with pytest.raises(ValueError, match="needs merge='density'"):
        DaskGranularBallClustering(merge="paper").fit(dX)
    with pytest.raises(ValueError, match="'max_balls' parameter"):
        DaskGranularBallClustering(max_balls=0).fit(dX)
    with pytest.raises(ValueError, match="known block sizes"):
        DaskGranularBallClustering(max_balls=100).fit(dX[dX[:, 0] > 0])
    with pytest.raises(ValueError, match="known block sizes"):
        DaskGranularBallClustering().fit(dX[dX[:, 0] > 0], sample_weight=da.ones(len(X), chunks=4000))
    with pytest.raises(ValueError, match="no row of positive weight"):
        DaskGranularBallClustering().fit(da.from_array(X[:0], chunks=(1, 3)))
    with pytest.raises(ValueError, match="2-D"):
        DaskGranularBallClustering().fit(da.from_array(X[:, 0], chunks=4000))
    with pytest.raises(ValueError, match=r"sample_weight.shape == \(10,\)"):
        DaskGranularBallClustering().fit(dX, sample_weight=da.ones(10, chunks=5))
    with pytest.raises(ValueError, match="a block of X holds values beyond"):
        DaskGranularBallClustering().fit(dX * 1e160)
    with pytest.raises(ValueError, match="NaN"):
        DaskGranularBallClustering().fit(da.where(dX > 5, np.nan, dX))
    model = DaskGranularBallClustering().fit(dX)
    with pytest.raises(ValueError, match="expecting 3 features"):
        model.predict(da.from_array(X[:, :2], chunks=100))
    with pytest.raises(ValueError, match="keeps only its balls"):
        model.kneighbors(X[:2])


def test_importing_granular_ball_does_not_import_dask():
    code = "import sys, granular_ball; print('dask' in sys.modules or 'distributed' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_fit_starts_a_stream_of_partial_fit_again(client):
    model = DaskGranularBallClustering().partial_fit(X[:200])
    model.fit(da.from_array(X, chunks=(3000, 3)))
    model.partial_fit(X[:10])
    assert model.balls_.masses.sum() == len(X) + 10
