"""The documentation site builds without a warning (Sphinx, numpydoc, MyST; warnings are errors)."""

import subprocess
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_the_docs_build_without_warnings(tmp_path):
    done = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                           str(DOCS), str(tmp_path / "html")], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    for page in ("index", "clustering", "gbrl", "method", "granular-balls", "gbrl-stage2", "api", "results"):
        assert (tmp_path / "html" / f"{page}.html").is_file(), page
    api = (tmp_path / "html" / "api.html").read_text()
    assert "GranularBallClustering" in api and "kneighbors" in api and "Trainer" in api


def test_the_readme_clustering_quick_start_runs():
    readme = (DOCS.parent / "README.md").read_text()
    block = readme.split("## Quick start: clustering", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    namespace = {}
    exec(compile(block, "README.md", "exec"), namespace)
    assert namespace["gbc"].n_clusters_ == 2 and namespace["idx"].shape == (5, 5)
