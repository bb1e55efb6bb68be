"""The ``gbrl`` command under faults: interrupted at every stage boundary (real SIGINT and SIGTERM
in a subprocess) it resumes to a finished run; bad settings and bad files stop it with exit 2 and
one line before any environment step; no result file is ever replaced by another stage's."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
from gbrl_adapter import runfiles
from gbrl_adapter.cli import main
from gbrl_adapter.training import CHECKPOINT

from test_gbrl_cli import TINY

DRIVER = Path(__file__).with_name("fault_driver.py")
RESULT_FILES = ("stage1_results.json", "results.json")
# (point, signal, whether the resumed run is the uninterrupted one: it is where the interruption
# came at a stage boundary; inside a stage the episode under way starts over)
POINTS = [("stage1", "INT", False), ("stage1-build", "TERM", True), ("stage1-save", "INT", True),
          ("stage1-eval", "TERM", True), ("stage2", "INT", False), ("stage2-rebuild", "TERM", False),
          ("final-eval", "TERM", True),
          ("plots", "INT", True)]


def _gbrl(*args, point=None, signal="INT"):
    command = [sys.executable, "-m", "gbrl_adapter.cli"] if point is None else [
        sys.executable, str(DRIVER), point, signal]
    return subprocess.run([*command, *args], capture_output=True, text=True, timeout=600)


def _results(run_dir):
    return {name: json.loads((run_dir / name).read_text()) for name in RESULT_FILES}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("whole") / "run"
    done = _gbrl("run", "--run-dir", str(run_dir), *TINY)
    assert done.returncode == 0, done.stderr
    return _results(run_dir)


@pytest.mark.parametrize("point, signal, exact", POINTS)
def test_an_interrupted_run_resumes_to_a_finished_one(point, signal, exact, uninterrupted, tmp_path):
    run_dir = tmp_path / "run"
    stopped = _gbrl("run", "--run-dir", str(run_dir), *TINY, point=point, signal=signal)
    assert stopped.returncode == {"INT": 130, "TERM": 143}[signal], stopped.stderr
    assert "Traceback" not in stopped.stderr
    assert stopped.stderr.strip().splitlines()[-1].startswith(
        "gbrl: interrupted" if signal == "INT" else "gbrl: terminated")
    assert not (run_dir / "results.json").exists()
    assert not list(run_dir.glob("*.tmp")), "a temporary file was left behind"
    resumed = _gbrl("run", "--run-dir", str(run_dir), "--resume", *TINY)
    assert resumed.returncode == 0, resumed.stderr
    results = _results(run_dir)
    assert [r["policy"] for r in results["results.json"]] == (
        ["stage 1 (simple-trained)"] * 2 + ["stage 2 (GBRL, no reward)"])
    if exact:
        assert results == uninterrupted


def test_interrupted_stage1_build_keeps_every_step(tmp_path, capsys):
    """The checkpoint is written before the VAE and ball build, at the last step of stage 1."""
    run_dir = tmp_path / "run"
    stopped = _gbrl("pretrain", "--run-dir", str(run_dir), *TINY, "--checkpoint-every", "300",
                    point="stage1-build", signal="TERM")
    assert stopped.returncode == 143, stopped.stderr
    state = torch.load(run_dir / CHECKPOINT, weights_only=False)
    assert (state["stage"], state["step"]) == ("pretrain", 500)
    assert main(["finetune", "--run-dir", str(run_dir), *TINY]) == 2     # not a traceback
    assert "stage 1 of" in capsys.readouterr().err
    # a resume that repeats one setting is checked against the checkpoint's, not the defaults
    assert main(["pretrain", "--run-dir", str(run_dir), "--resume", "--buffer-size", "100000",
                 "--no-progress"]) == 0


def test_a_finished_stage_is_never_scored_again(tmp_path, capsys):
    run_dir = str(tmp_path / "run")
    assert main(["pretrain", "--run-dir", run_dir, *TINY]) == 0
    stage1 = (tmp_path / "run" / "stage1_results.json").read_bytes()
    assert main(["pretrain", "--run-dir", run_dir, "--resume", *TINY]) == 2
    assert "stage1_results.json already" in capsys.readouterr().err
    assert main(["finetune", "--run-dir", run_dir, *TINY]) == 0
    rows = json.loads((tmp_path / "run" / "results.json").read_text())
    assert [r["policy"] for r in rows] == ["stage 1 (simple-trained)"] * 2 + ["stage 2 (GBRL, no reward)"]
    results = (tmp_path / "run" / "results.json").read_bytes()
    for command in (["finetune"], ["finetune", "--resume"], ["run", "--resume"], ["pretrain", "--resume"]):
        assert main([*command, "--run-dir", run_dir, *TINY]) == 2
        assert "already" in capsys.readouterr().err
    assert (tmp_path / "run" / "stage1_results.json").read_bytes() == stage1
    assert (tmp_path / "run" / "results.json").read_bytes() == results


BAD_SETTINGS = [
    (["--checkpoint-every", "0"], "--checkpoint-every 0: must be an integer >= 1"),
    (["--eval-every", "0"], "--eval-every 0: must be an integer >= 1"),
    (["--vae-every", "0"], "--vae-every 0: must be an integer >= 1"),
    (["--rebuild-every", "0"], "--rebuild-every 0: must be an integer >= 1"),
    (["--buffer-size", "0"], "--buffer-size 0: must be an integer >= 1"),
    (["--buffer-size", "16"], "--buffer-size 16: must hold at least one minibatch"),
    (["--threads", "0"], "--threads 0: must be an integer >= 1"),
    (["--rollout-steps", "0"], "--rollout-steps 0: must be an integer >= 1"),
    (["--batch-size", "0"], "--batch-size 0: must be an integer >= 1"),
    (["--eval-episodes", "0"], "--eval-episodes 0: must be an integer >= 1"),
    (["--finetune-steps", "-7"], "--finetune-steps -7: must be an integer >= 0"),
    (["--pretrain-steps", "0"], "--pretrain-steps 0: must be an integer >= 1"),
    (["--gamma", "1.5"], "--gamma 1.5: must be a finite number in [0, 1]"),
    (["--vae-lr", "nan"], "--vae-lr nan: must be a finite number > 0"),
    (["--hidden", "64", "0"], "--hidden 64 0: must be one or more integer widths >= 1"),
    (["--device", "cuda:99"], "device='cuda:99': CUDA is not available"),
    (["--simple-env", "foo:Bar-v0"], "cannot make environment 'foo:Bar-v0'"),
    (["--algo", "ppo", "--exploration-noise", "0.3"], "--exploration-noise applies to --algo ddpg or td3, not ppo"),
    (["--rollout-steps", "512"], "--rollout-steps applies to --algo ppo, not td3"),
]


@pytest.mark.parametrize("args, message", BAD_SETTINGS)
def test_a_bad_setting_stops_before_training_with_one_line(args, message, tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert main(["run", "--run-dir", str(run_dir), *TINY, *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("gbrl: error: ") and message in err, err
    assert not (run_dir / "log.csv").exists()


def test_a_bad_setting_in_a_real_process_exits_2_with_one_line(tmp_path):
    done = _gbrl("run", "--run-dir", str(tmp_path / "run"), "--batch-size", "0")
    assert done.returncode == 2 and done.stderr == "gbrl: error: --batch-size 0: must be an integer >= 1\n"


@pytest.fixture(scope="module")
def stage1_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("stage1") / "run"
    assert main(["pretrain", "--run-dir", str(run_dir), *TINY]) == 0
    return run_dir


def _copy(run_dir, tmp_path):
    copy = tmp_path / "copy"
    copy.mkdir()
    (copy / CHECKPOINT).write_bytes((run_dir / CHECKPOINT).read_bytes())
    return copy


@pytest.mark.parametrize("damage, message", [
    (lambda s: s.pop("replay"), "incomplete: it lacks replay"),
    (lambda s: s.pop("encoder"), "incomplete: it lacks encoder"),
    (lambda s: next(iter(s["agent"]["modules"].values())).__setitem__(
        next(iter(next(iter(s["agent"]["modules"].values())))), torch.tensor([float("nan")])),
     "non-finite numbers (NaN or inf) in agent.modules."),
])
def test_a_damaged_checkpoint_stops_with_one_line(damage, message, stage1_run, tmp_path, capsys):
    copy = _copy(stage1_run, tmp_path)
    state = torch.load(copy / CHECKPOINT, weights_only=False)
    damage(state)
    torch.save(state, copy / CHECKPOINT)
    for command in (["finetune"], ["evaluate"]):
        extra = [] if command == ["evaluate"] else TINY
        assert main([*command, "--run-dir", str(copy), *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err


def test_evaluate_in_a_scenario_with_other_spaces_is_refused(stage1_run, capsys):
    assert main(["evaluate", "--run-dir", str(stage1_run), "--env", "Pendulum-v1"]) == 2
    assert "observation spaces differ" in capsys.readouterr().err
    assert main(["evaluate", "--run-dir", str(stage1_run), "--episodes", "0"]) == 2
    assert "--episodes 0: must be an integer >= 1" in capsys.readouterr().err


def test_a_run_dir_that_is_a_file_or_unwritable_is_refused_before_training(tmp_path, monkeypatch, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    assert main(["run", "--run-dir", str(afile), *TINY]) == 2
    assert "is a file, not a directory" in capsys.readouterr().err

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(runfiles.tempfile, "TemporaryFile", refuse)
    assert main(["run", "--run-dir", str(tmp_path / "run"), *TINY]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not writable: Permission denied" in err
    assert not (tmp_path / "run" / "log.csv").exists()


def test_a_disk_full_at_a_save_keeps_the_old_checkpoint(stage1_run, tmp_path, monkeypatch, capsys):
    copy = _copy(stage1_run, tmp_path)
    before = (copy / CHECKPOINT).read_bytes()

    def half_then_full(obj, fh, *args, **kwargs):
        fh.write(b"half a checkpoint")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", half_then_full)
    assert main(["finetune", "--run-dir", str(copy), *TINY]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "checkpoint.pt: No space left on device" in err, err
    assert (copy / CHECKPOINT).read_bytes() == before and not list(copy.glob("*.tmp"))
    assert not (copy / "results.json").exists()


def test_a_fresh_run_beside_another_runs_results_is_refused(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "stage1_results.json").write_text("[]")
    assert main(["run", "--run-dir", str(run_dir), *TINY]) == 2
    assert "stage1_results.json of another run" in capsys.readouterr().err


def test_a_stale_temporary_is_removed(stage1_run, tmp_path):
    copy = _copy(stage1_run, tmp_path)
    (copy / "checkpoint.pt.tmp").write_bytes(b"half a checkpoint")
    (copy / "notes.tmp").write_text("a user's file")
    (copy / "folder.tmp").mkdir()
    assert main(["evaluate", "--run-dir", str(copy), "--episodes", "1"]) == 0
    assert main(["finetune", "--run-dir", str(copy), *TINY]) == 0
    assert not (copy / "checkpoint.pt.tmp").exists()
    assert (copy / "notes.tmp").read_text() == "a user's file" and (copy / "folder.tmp").is_dir()
