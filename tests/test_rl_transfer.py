"""benchmarks/rl_transfer.py's cache of stage 1 runs, which every row of a seed starts from."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import rl_transfer  # noqa: E402

from gbrl_adapter.training import CHECKPOINT  # noqa: E402

TIMES = {"wall_s": 1.0, "cpu_s": 0.5}


def test_an_interrupted_stage1_starts_over_and_a_finished_one_is_kept(tmp_path):
    cache = tmp_path / "stage1" / "seed0"
    cache.mkdir(parents=True)
    (cache / CHECKPOINT).write_text("an interrupted attempt's checkpoint")
    (cache / "log.csv").write_text("its evaluations")
    found = []

    def build(path):
        found.append(sorted(p.name for p in cache.iterdir()))
        path.write_text("finished")
        return TIMES

    path, times = rl_transfer._cached_stage1(cache, build)
    assert found == [[]]                 # built from nothing: not resumed, no stale log
    assert path.read_text() == "finished" and times == TIMES

    def rebuild(path):
        pytest.fail("a finished stage 1 was built again")

    assert rl_transfer._cached_stage1(cache, rebuild) == (path, TIMES)
    assert path.read_text() == "finished"
