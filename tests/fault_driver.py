"""``gbrl`` that sends itself one signal at a named point of a run (tests/test_cli_faults.py).

    python tests/fault_driver.py POINT INT|TERM <gbrl arguments>

The signal is real (``os.kill`` of the process itself), so the CLI's own handlers meet it
exactly where a user's Ctrl-C or a scheduler's SIGTERM would land at that point.
"""

import os
import signal
import sys

from gbrl_adapter import approximator, cli, plots, training


def _send_once(owner, name, when):
    """Wrap ``owner.name`` so that the first call for which ``when(*args)`` holds signals first."""
    original, fired = getattr(owner, name), []

    def wrapper(*args, **kwargs):
        if not fired and when(*args, **kwargs):
            fired.append(True)
            os.kill(os.getpid(), SIGNAL)
        return original(*args, **kwargs)

    setattr(owner, name, wrapper)


def _second_checkpoint_write():
    """Inside the checkpoint's second write (stage 1's end, after the balls): the temporary file
    is written, the rename has not happened."""
    original, calls = training.write_atomically, []

    def wrapper(path, write):
        calls.append(path)

        def write_then_signal(fh):
            write(fh)
            if len(calls) == 2:
                os.kill(os.getpid(), SIGNAL)
        return original(path, write_then_signal)

    training.write_atomically = wrapper


def _second_ball_build():
    """Inside the balls' second build (stage 2's first rebuild), after the VAE was retrained."""
    original, calls = approximator.ValueApproximator.fit, []

    def wrapper(self, *args):
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), SIGNAL)
        return original(self, *args)

    approximator.ValueApproximator.fit = wrapper


POINTS = {
    "stage1": lambda: _send_once(training.Trainer, "_periodic",
                                 lambda self, steps: self.stage == "pretrain" and self.step == 250),
    "stage1-build": lambda: _send_once(training.Trainer, "build_balls", lambda self: self.stage == "pretrain"),
    "stage1-save": _second_checkpoint_write,
    "stage1-eval": lambda: _send_once(cli, "_evaluate_both", lambda t, n, label: label.startswith("stage 1")),
    "stage2": lambda: _send_once(training.Trainer, "_periodic",
                                 lambda self, steps: self.stage == "finetune" and self.step == 150),
    "stage2-rebuild": _second_ball_build,
    "final-eval": lambda: _send_once(cli, "_evaluate_both", lambda t, n, label: label.startswith("stage 2")),
    "plots": lambda: _send_once(plots, "latent_space", lambda *args: True),
}

if __name__ == "__main__":
    point, sig, argv = sys.argv[1], sys.argv[2], sys.argv[3:]
    SIGNAL = {"INT": signal.SIGINT, "TERM": signal.SIGTERM}[sig]
    # a shell that starts the tests in the background leaves SIGINT ignored in its children;
    # the point here is the CLI meeting a Ctrl-C, so Python's own handler is put back
    signal.signal(signal.SIGINT, signal.default_int_handler)
    POINTS[point]()
    sys.exit(cli.main(argv))
