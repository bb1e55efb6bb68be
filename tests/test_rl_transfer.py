"""benchmarks/rl_transfer.py's cache of stage 1 runs, which every row of a seed starts from."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import rl_transfer  # noqa: E402

from gbrl_adapter.training import CHECKPOINT  # noqa: E402

TIMES = {"wall_s": 1.0, "cpu_s": 0.5}


def _cache(tmp_path, stage, monkeypatch):
    """A seed's stage 1 cache holding a checkpoint of ``stage`` and its log, without the times
    that a finished build writes last, beside another seed's cache."""
    cache = tmp_path / "stage1" / "seed0"
    cache.mkdir(parents=True)
    (cache / CHECKPOINT).write_text(f"a checkpoint in stage {stage}")
    (cache / "log.csv").write_text("its evaluations")
    (tmp_path / "stage1" / "seed1").mkdir()
    monkeypatch.setattr(rl_transfer, "read_checkpoint", lambda path: {"stage": stage})
    return cache


def test_an_interrupted_stage1_starts_over_and_a_finished_one_is_kept(tmp_path, monkeypatch):
    cache = _cache(tmp_path, "pretrain", monkeypatch)
    found = []

    def build(path):
        found.append(sorted(p.name for p in cache.iterdir()))
        path.write_text("finished")
        return TIMES

    path, times = rl_transfer._cached_stage1(cache, build)
    assert found == [[]]                 # built from nothing: not resumed, no stale log
    assert path.read_text() == "finished" and times == TIMES
    assert (tmp_path / "stage1" / "seed1").is_dir()

    def rebuild(path):
        pytest.fail("a finished stage 1 was built again")

    assert rl_transfer._cached_stage1(cache, rebuild) == (path, TIMES)
    assert path.read_text() == "finished"


def test_a_finished_checkpoint_without_its_times_is_not_deleted(tmp_path, monkeypatch):
    cache = _cache(tmp_path, "finetune", monkeypatch)
    found = []

    def build(path):
        found.append(sorted(p.name for p in cache.iterdir()))
        return TIMES

    assert rl_transfer._cached_stage1(cache, build) == (cache / CHECKPOINT, TIMES)
    assert found == [[CHECKPOINT, "log.csv"]]
