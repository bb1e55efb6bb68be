"""ARI of granular-ball clustering (defaults and the paper's literal rules) against K-means with
the true k, DBSCAN and HDBSCAN with their defaults, on the quality suite (benchmarks/datasets.py).

    python benchmarks/quality.py            # prints a Markdown table
"""

import sys
import warnings
from pathlib import Path

import numpy as np
from sklearn.cluster import DBSCAN, HDBSCAN, KMeans
from sklearn.metrics import adjusted_rand_score

sys.path.insert(0, str(Path(__file__).parent))
from datasets import quality_suite  # noqa: E402

from granular_ball import GranularBallClustering  # noqa: E402

PAPER = dict(split_iterations=0, merge="paper")
METHODS = {
    "GB (defaults)": lambda X, k: GranularBallClustering().fit_predict(X),
    "GB (paper rules)": lambda X, k: GranularBallClustering(**PAPER).fit_predict(X),
    "GB (paper, freeze)": lambda X, k: GranularBallClustering(capacity_mode="freeze", **PAPER).fit_predict(X),
    "KMeans (true k)": lambda X, k: KMeans(k, n_init=10, random_state=0).fit_predict(X),
    "DBSCAN (defaults)": lambda X, k: DBSCAN().fit_predict(X),
    "HDBSCAN (defaults)": lambda X, k: HDBSCAN(copy=True).fit_predict(X),
}


def main():
    warnings.simplefilter("ignore", FutureWarning)
    names = list(METHODS)
    print("| data | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    totals = np.zeros(len(names))
    suite = quality_suite()
    for data, X, y in suite:
        k = len(np.unique(y))
        scores = [adjusted_rand_score(y, METHODS[m](X, k)) for m in names]
        totals += scores
        print(f"| {data} | " + " | ".join(f"{s:.2f}" for s in scores) + " |")
    print("| **mean** | " + " | ".join(f"**{t / len(suite):.2f}**" for t in totals) + " |")


if __name__ == "__main__":
    main()
