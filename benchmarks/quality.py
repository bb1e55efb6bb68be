"""ARI and NMI of granular-ball clustering (defaults, the former default and the paper's literal
rules) against K-means with the true k, DBSCAN with its defaults on standardised data, DBSCAN with
the eps from a grid that scores best against the true labels (oracle-tuned: it sees the labels,
no other row does), and HDBSCAN with its defaults, on the quality suite (benchmarks/datasets.py);
then how GB's mean ARI moves with its two size parameters, GB given the true number of
clusters (``n_clusters``) against the clusterers that take one, and ``partial_fit`` over 10
chunks and in chunks of 15 rows against one fit.

    python benchmarks/quality.py             # tables into benchmarks/RESULTS.md, and printed
    python benchmarks/quality.py --no-write  # printed only
"""

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
from sklearn.cluster import DBSCAN, HDBSCAN, AgglomerativeClustering, Birch, KMeans
from sklearn.metrics import adjusted_rand_score, normalized_mutual_info_score
from sklearn.preprocessing import StandardScaler

sys.path.insert(0, str(Path(__file__).parent))
from datasets import held_out_suite, quality_suite
from results_md import replace_section

from granular_ball import GranularBallClustering

EQ14 = {"capacity_mode": "reject", "merge": "extent"}
PAPER = {"capacity_mode": "reject", "split_iterations": 0, "merge": "paper"}
EPS_GRID = np.geomspace(0.02, 3.0, 30)


def dbscan_oracle(X, y):
    """DBSCAN (min_samples 5) on standardised X with the eps of EPS_GRID that maximises the ARI."""
    Xs = StandardScaler().fit_transform(X)
    runs = [DBSCAN(eps=eps).fit_predict(Xs) for eps in EPS_GRID]
    return max(runs, key=lambda labels: adjusted_rand_score(y, labels))


METHODS = {
    "GB (defaults: density merge)": lambda X, y: GranularBallClustering().fit_predict(X),
    "GB (Eq. 14 extent, reject)": lambda X, y: GranularBallClustering(**EQ14).fit_predict(X),
    "GB (paper rules)": lambda X, y: GranularBallClustering(**PAPER).fit_predict(X),
    "KMeans (true k)": lambda X, y: KMeans(len(np.unique(y)), n_init=10, random_state=0).fit_predict(X),
    "DBSCAN (defaults, standardised)": lambda X, y: DBSCAN().fit_predict(StandardScaler().fit_transform(X)),
    "DBSCAN (oracle-tuned eps)": dbscan_oracle,
    "HDBSCAN (defaults)": lambda X, y: HDBSCAN(copy=True).fit_predict(X),
}
GIVEN_K = {  # the clusterers given the true number of clusters k
    "GB (n_clusters=k)": lambda X, k: GranularBallClustering(n_clusters=k).fit_predict(X),
    "KMeans": lambda X, k: KMeans(k, n_init=10, random_state=0).fit_predict(X),
    "Agglomerative (ward)": lambda X, k: AgglomerativeClustering(k, linkage="ward").fit_predict(X),
    "Agglomerative (single)": lambda X, k: AgglomerativeClustering(k, linkage="single").fit_predict(X),
    "Birch": lambda X, k: Birch(n_clusters=k).fit_predict(X),
}
SENSITIVITY = {"min_capacity": [5, 10, 20], "min_cluster_size": [None, 10, 20, 30, 50, 100]}


def _score_table(title, suite, names, labels, score):
    """A Markdown table of ``score`` per data set and method, with the mean as its last row."""
    lines = [title, "", "| data | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    totals = np.zeros(len(names))
    for data, _, y in suite:
        scores = [score(y, labels[data, m]) for m in names]
        totals += scores
        lines.append(f"| {data} | " + " | ".join(f"{v:.2f}" for v in scores) + " |")
    lines.append("| **mean** | " + " | ".join(f"**{t / len(suite):.2f}**" for t in totals) + " |")
    return "\n".join(lines)


def _labels(suite, names):
    return {(data, m): METHODS[m](X, y) for data, X, y in suite for m in names}


def score_tables(suite):
    names = list(METHODS)
    labels = _labels(suite, names)
    return [_score_table(f"**{title}**", suite, names, labels, score)
            for title, score in (("Adjusted Rand index", adjusted_rand_score),
                                 ("Normalised mutual information", normalized_mutual_info_score))]


def given_k_table(suite):
    """ARI of the clusterers given the true k, on the quality suite."""
    names = list(GIVEN_K)
    labels = {(data, m): GIVEN_K[m](X, len(np.unique(y))) for data, X, y in suite for m in names}
    return _score_table("**Given the true number of clusters k: ARI**", suite, names, labels,
                        adjusted_rand_score)


def held_out_table(suite):
    """Mean ARI on data the defaults were not chosen on, for the methods without labels."""
    names = [m for m in METHODS if m != "DBSCAN (oracle-tuned eps)"]
    title = ("**Held out: mean ARI on data the defaults were not chosen on** "
             "(`benchmarks/datasets.py: held_out_suite`)")
    return _score_table(title, suite, names, _labels(suite, names), adjusted_rand_score)


def sensitivity_table(suite):
    """Mean ARI of the default GB over the suite for each (min_capacity, min_cluster_size)."""
    sizes = SENSITIVITY["min_cluster_size"]
    head = " | ".join("default" if s is None else str(s) for s in sizes)
    title = ("**Mean ARI of GB (density merge) by min_capacity (rows) and min_cluster_size "
             "(columns; default: min(3 min_capacity, ceil(2 sqrt(n))), at least n / 1000)**")
    lines = [title, "",
             f"| min_capacity | {head} |", "|---" * (len(sizes) + 1) + "|"]
    for eta in SENSITIVITY["min_capacity"]:
        means = [np.mean([adjusted_rand_score(y, GranularBallClustering(
            min_capacity=eta, min_cluster_size=s).fit_predict(X)) for _, X, y in suite]) for s in sizes]
        lines.append(f"| {eta} | " + " | ".join(f"{m:.2f}" for m in means) + " |")
    return "\n".join(lines)


CHUNKS = 10


def _chunked(X, order, chunks=CHUNKS, **params):
    """GB (the defaults, or ``params``) fed the rows in ``chunks`` chunks of ``order`` by
    ``partial_fit``; the labels of every row by the final model's predict."""
    gbc = GranularBallClustering(**params)
    for part in np.array_split(order, chunks):
        gbc.partial_fit(X[part])
    return gbc.predict(X)


STREAMS = 5   # shuffled streams per set, and 90% subsamples for the fit's own sensitivity


def _below(difference):
    """Whether an ARI difference, as the table prints it (2 decimals), is more than 0.02 below."""
    return round(float(difference), 2) < -0.02


def _streams_against(fit, X, y, **params):
    """ARI against the truth, less one fit's ``fit``, of ``_chunked`` (``params``) over the
    ``STREAMS`` shuffled streams, and over the rows in file order."""
    shuffled = [adjusted_rand_score(y, _chunked(X, np.random.default_rng(s).permutation(len(X)),
                                                **params)) - fit for s in range(STREAMS)]
    return shuffled, adjusted_rand_score(y, _chunked(X, np.arange(len(X)), **params)) - fit


def partial_fit_table(*suites):
    """ARI against the truth of one fit and of partial_fit over 10 chunks (shuffled streams, and
    the rows in the data set's own order, which some sets sort by class), with the default
    buffer and with ``buffer_size=1`` (each chunk split as it comes), and the control: how far
    one fit moves when 10% of the rows are left out."""
    lines = [f"**partial_fit over {CHUNKS} chunks against one fit: ARI against the true labels**",
             "", "| data | rows | fit | fit of 90% of the rows - fit (mean, min) | "
             f"chunks, {STREAMS} shuffled streams - fit (mean, min) | chunks, in file order - fit | "
             "buffer_size=1: shuffled - fit (mean, min) | buffer_size=1: in file order - fit |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    met = {"shuffled": 0, "in file order": 0}
    met_each = {"shuffled": 0, "in file order": 0}
    unstable_misses, n_sets = 0, 0
    for data, X, y in [row for suite in suites for row in suite]:
        fit = adjusted_rand_score(y, GranularBallClustering().fit_predict(X))
        keep = [np.random.default_rng(s).random(len(X)) < 0.9 for s in range(STREAMS)]
        sub = [adjusted_rand_score(y[k], GranularBallClustering().fit_predict(X[k])) - fit for k in keep]
        shuffled, in_order = _streams_against(fit, X, y)
        each, each_in_order = _streams_against(fit, X, y, buffer_size=1)
        misses = [_below(np.mean(shuffled)), _below(in_order)]
        met["shuffled"] += not misses[0]
        met["in file order"] += not misses[1]
        met_each["shuffled"] += not _below(np.mean(each))
        met_each["in file order"] += not _below(each_in_order)
        unstable_misses += any(misses) and _below(min(sub))
        n_sets += 1
        lines.append(f"| {data} | {len(X)} | {fit:.2f} | {np.mean(sub):+.2f}, {min(sub):+.2f} | "
                     f"{np.mean(shuffled):+.2f}, {min(shuffled):+.2f} | {in_order:+.2f} | "
                     f"{np.mean(each):+.2f}, {min(each):+.2f} | {each_in_order:+.2f} |")
    lines += ["", f"Within 0.02 of one fit (or above it), at the default buffer_size "
              f"({GranularBallClustering().buffer_size} rows): {met['shuffled']} of {n_sets} sets "
              f"on the shuffled streams' mean, {met['in file order']} of {n_sets} in file order "
              f"(buffer_size=1: {met_each['shuffled']} and {met_each['in file order']}). Of the "
              f"sets that miss in either at the default, {unstable_misses} are sets where one fit "
              "itself loses more than 0.02 when 10% of the rows are left out. A set of at most "
              "buffer_size rows is held whole until its last chunk: its stream is one fit."]
    return "\n".join(lines)


SMALL_CHUNK = 15    # rows per chunk of small_chunks_table


def small_chunks_table(*suites):
    """ARI against the truth of one fit and of partial_fit in chunks of ``SMALL_CHUNK`` rows (one
    shuffled stream), with the default buffer and with ``buffer_size=1``."""
    lines = [f"**partial_fit in chunks of {SMALL_CHUNK} rows against one fit: ARI against the true "
             "labels (one shuffled stream)**", "",
             "| data | rows | chunks | fit | default buffer - fit | buffer_size=1 - fit |",
             "|---|---:|---:|---:|---:|---:|"]
    for data, X, y in [row for suite in suites for row in suite]:
        fit = adjusted_rand_score(y, GranularBallClustering().fit_predict(X))
        order = np.random.default_rng(0).permutation(len(X))
        chunks = int(np.ceil(len(X) / SMALL_CHUNK))
        held, each = (adjusted_rand_score(y, _chunked(X, order, chunks, **params)) - fit
                      for params in ({}, {"buffer_size": 1}))
        lines.append(f"| {data} | {len(X)} | {chunks} | {fit:.2f} | {held:+.2f} | {each:+.2f} |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    args = parser.parse_args()
    warnings.simplefilter("ignore", FutureWarning)
    suite = quality_suite()
    held_out = held_out_suite()
    text = "\n\n".join(score_tables(suite) + [sensitivity_table(suite), held_out_table(held_out),
                                                given_k_table(suite), partial_fit_table(suite, held_out),
                                                small_chunks_table(suite, held_out)])
    print(text)
    if not args.no_write:
        replace_section("quality", "Clustering quality: `python benchmarks/quality.py`", text)


if __name__ == "__main__":
    main()
