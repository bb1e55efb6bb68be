"""The run directory's files: checked before training, written atomically and durably.

A file is written to ``<name>.tmp``, flushed and fsync'ed, renamed over ``<name>`` and the
directory fsync'ed, so that an interruption or a crash at any point leaves either the old file
or the new one, never a part of one.
"""

import os
import tempfile
from pathlib import Path

TMP_SUFFIX = ".tmp"
CHECKPOINT, CONFIG = "checkpoint.pt", "config.json"
STAGE1_RESULTS, RESULTS = "stage1_results.json", "results.json"
WRITTEN = (CHECKPOINT, CONFIG, STAGE1_RESULTS, RESULTS)     # the files written atomically


def prepare_run_dir(run_dir):
    """Create ``run_dir`` if needed and check that files can be written in it; remove the
    temporaries that an interrupted write of one of ``WRITTEN`` left. A ValueError says what
    is wrong. One process writes a run directory at a time."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise ValueError(f"run directory {run_dir} is a file, not a directory")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=run_dir) as probe:
            probe.write(b"\0" * 4096)
            probe.flush()
            os.fsync(probe.fileno())
        for name in WRITTEN:
            stale = run_dir / (name + TMP_SUFFIX)
            if stale.is_file():
                stale.unlink()
    except OSError as err:
        raise ValueError(f"run directory {run_dir} is not writable: {err.strerror or err}") from err
    return run_dir


def write_atomically(path, write):
    """Write ``path`` through ``write(binary_file)``, atomically and durably (module docstring);
    a ValueError naming the file if it cannot be written (the old file is then untouched)."""
    path = Path(path)
    tmp = path.with_name(path.name + TMP_SUFFIX)
    try:
        with open(tmp, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as err:       # an interrupt too: no temporary is left behind
        tmp.unlink(missing_ok=True)
        if isinstance(err, OSError):
            raise ValueError(f"cannot write {path}: {err.strerror or err}") from err
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)
    return path


def write_text(path, text):
    """``write_atomically`` for a text file (UTF-8)."""
    return write_atomically(path, lambda fh: fh.write(text.encode("utf-8")))
