"""`python -m host export RUN.mcap --csv OUT`: log.csv rebuilt from a recording, byte for byte.

The /controller channel holds each row as the loop gave it (JSON keeps a float's every digit and
tells ints from floats), and the columns are in the run's metadata; RunLog writes them as the run
did."""

from __future__ import annotations

import sys
from pathlib import Path

from host.outputs import RunLog
from host.recording.channels import CONTROLLER
from host.recording.mcap_reader import RecordingError, read_recording

EXIT_OK, EXIT_USAGE = 0, 2


def export_csv(mcap: Path, out: Path) -> int:
    try:
        recording = read_recording(mcap, {CONTROLLER})
    except RecordingError as exc:
        print(f"host export: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    recording.warn_if_cut("export")
    try:
        log = RunLog(out, recording.facts["columns"].split(","))
    except OSError as exc:
        print(f"host export: error: --csv {out}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    try:
        for row in recording.json(CONTROLLER):
            log.write(row)
    finally:
        log.close()
    print(f"{out}: {log.rows:,} rows")
    return EXIT_OK
