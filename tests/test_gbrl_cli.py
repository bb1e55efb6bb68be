"""The ``gbrl`` command line: a tiny run writes its run directory; bad input gets a clear message."""

import json

import pytest

pytest.importorskip("torch")
from gbrl_adapter.cli import main

TINY = ["--pretrain-steps", "500", "--finetune-steps", "300", "--learning-starts", "200",
        "--eval-every", "250", "--eval-episodes", "2", "--hidden", "32", "32", "--vae-hidden", "32",
        "--vae-every", "250", "--vae-steps", "10", "--rebuild-every", "150", "--batch-size", "32",
        "--no-progress"]


def test_run_on_a_tiny_budget_writes_its_run_directory(tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert main(["run", "--run-dir", str(run_dir), *TINY]) == 0
    out = capsys.readouterr().out
    assert "stage 2 (GBRL, no reward)" in out and "GridMaze-Large-v0" in out
    for name in ("config.json", "log.csv", "checkpoint.pt", "results.json", "learning_curves.png",
                 "latent_space.png"):
        assert (run_dir / name).is_file(), name
    config = json.loads((run_dir / "config.json").read_text())
    assert config["pretrain_steps"] == 500 and config["algo"] == "td3"
    rows = json.loads((run_dir / "results.json").read_text())
    assert [r["policy"] for r in rows] == ["stage 1 (simple-trained)"] * 2 + ["stage 2 (GBRL, no reward)"]
    assert all(0.0 <= r["success"] <= 1.0 for r in rows)

    assert main(["evaluate", "--run-dir", str(run_dir), "--episodes", "2"]) == 0
    assert "fine-tuned" in capsys.readouterr().out
    before = (run_dir / "results.json").read_bytes()
    for again in ([], ["--resume"]):        # a finished run is never trained or scored again
        assert main(["run", "--run-dir", str(run_dir), *again, *TINY]) == 2
        assert "finished" in capsys.readouterr().err
    assert (run_dir / "results.json").read_bytes() == before


def test_run_in_one_scenario_prints_each_row_once(tmp_path, capsys):
    """A positive control (the same id for both scenarios): one stage 1 row, one stage 2 row."""
    run_dir = tmp_path / "run"
    same = ["--simple-env", "GridMaze-Small-v0", "--complex-env", "GridMaze-Small-v0"]
    assert main(["run", "--run-dir", str(run_dir), *same, *TINY]) == 0
    table = capsys.readouterr().out.split("\n\nrun directory")[0].splitlines()
    assert len(table) == 3 and all("GridMaze-Small-v0" in line for line in table[1:]), table
    rows = json.loads((run_dir / "results.json").read_text())
    assert [r["policy"] for r in rows] == ["stage 1 (simple-trained)", "stage 2 (GBRL, no reward)"]


def test_pretrain_then_finetune(tmp_path, capsys):
    run_dir = str(tmp_path / "run")
    assert main(["finetune", "--run-dir", run_dir, *TINY]) == 2
    assert "holds no checkpoint" in capsys.readouterr().err
    assert main(["pretrain", "--run-dir", run_dir, "--algo", "ddpg", *TINY]) == 0
    assert main(["finetune", "--run-dir", run_dir, "--algo", "td3", *TINY]) == 2
    assert "made with algo='ddpg'" in capsys.readouterr().err
    assert main(["finetune", "--run-dir", run_dir, *TINY]) == 0


@pytest.mark.parametrize("args, message", [
    (["--simple-env", "NoSuchEnv-v0"], "cannot make environment"),
    (["--simple-env", "CartPole-v1", "--complex-env", "CartPole-v1"], "needs a continuous"),
])
def test_bad_setup_exits_with_a_message(args, message, tmp_path, capsys):
    assert main(["run", "--run-dir", str(tmp_path / "run"), *args, *TINY]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_help_explains_the_options(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for option in ("--scenario", "--algo", "--seed", "--device", "--threads", "--resume",
                   "--segmenter", "--scope", "--min-capacity", "--n-neighbors"):
        assert option in text
