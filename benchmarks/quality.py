"""ARI and NMI of granular-ball clustering (defaults and the paper's literal rules) against K-means
with the true k, DBSCAN with its defaults on standardised data, DBSCAN with the eps from a grid
that scores best against the true labels (oracle-tuned: it sees the labels, no other row does),
and HDBSCAN with its defaults, on the quality suite (benchmarks/datasets.py).

    python benchmarks/quality.py            # prints two Markdown tables (ARI, NMI)
"""

import sys
import warnings
from pathlib import Path

import numpy as np
from sklearn.cluster import DBSCAN, HDBSCAN, KMeans
from sklearn.metrics import adjusted_rand_score, normalized_mutual_info_score
from sklearn.preprocessing import StandardScaler

sys.path.insert(0, str(Path(__file__).parent))
from datasets import quality_suite

from granular_ball import GranularBallClustering

PAPER = {"split_iterations": 0, "merge": "paper"}
EPS_GRID = np.geomspace(0.02, 3.0, 30)


def dbscan_oracle(X, y):
    """DBSCAN (min_samples 5) on standardised X with the eps of EPS_GRID that maximises the ARI."""
    Xs = StandardScaler().fit_transform(X)
    runs = [DBSCAN(eps=eps).fit_predict(Xs) for eps in EPS_GRID]
    return max(runs, key=lambda labels: adjusted_rand_score(y, labels))


METHODS = {
    "GB (defaults)": lambda X, y: GranularBallClustering().fit_predict(X),
    "GB (paper rules)": lambda X, y: GranularBallClustering(**PAPER).fit_predict(X),
    "GB (paper, freeze)": lambda X, y: GranularBallClustering(capacity_mode="freeze", **PAPER).fit_predict(X),
    "KMeans (true k)": lambda X, y: KMeans(len(np.unique(y)), n_init=10, random_state=0).fit_predict(X),
    "DBSCAN (defaults, standardised)": lambda X, y: DBSCAN().fit_predict(StandardScaler().fit_transform(X)),
    "DBSCAN (oracle-tuned eps)": dbscan_oracle,
    "HDBSCAN (defaults)": lambda X, y: HDBSCAN(copy=True).fit_predict(X),
}


def main():
    warnings.simplefilter("ignore", FutureWarning)
    names = list(METHODS)
    suite = quality_suite()
    labels = {(data, m): METHODS[m](X, y) for data, X, y in suite for m in names}
    for title, score in (("Adjusted Rand index", adjusted_rand_score),
                         ("Normalised mutual information", normalized_mutual_info_score)):
        print(f"\n{title}\n\n| data | " + " | ".join(names) + " |")
        print("|---" * (len(names) + 1) + "|")
        totals = np.zeros(len(names))
        for data, _, y in suite:
            scores = [score(y, labels[data, m]) for m in names]
            totals += scores
            print(f"| {data} | " + " | ".join(f"{s:.2f}" for s in scores) + " |")
        print("| **mean** | " + " | ".join(f"**{t / len(suite):.2f}**" for t in totals) + " |")


if __name__ == "__main__":
    main()
