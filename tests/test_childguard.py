"""A command that reads recordings runs in a child process: rerun's reader aborting the process
(a Rust panic, built to abort) is one line naming the user's file, exit 2, no half file left."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

from viz_helpers import ENV

#: A child that says what a Rust panic says on stderr, leaves a half-written output named as
#: export names it, and aborts; before the panic, a line of its own (a warning) and a
#: progress bar's carriage returns, which pass through.
ABORTING = textwrap.dedent(
    """
    import os, sys
    from pathlib import Path
    from piezoviz.childguard import PARTIAL_SUFFIX, PROGRESS_TTY_ENV, partial_prefix, run_guarded

    rec, out = Path(sys.argv[1]), Path(sys.argv[2])

    def body() -> int:
        os.write(2, b"piezoviz: warning: before\\n10%\\r20%\\r")
        (out.parent / (partial_prefix(out) + "abcdefgh" + PARTIAL_SUFFIX)).write_bytes(b"half")
        if sys.argv[3] == "abort":
            os.write(2, b"\\nthread '<unnamed>' (1) panicked at src/buffer.rs:299:9:\\n"
                        b"the offset of the new Buffer cannot exceed the existing length\\n"
                        b"stack backtrace:\\n   0: rust_begin_unwind\\n")
            os.abort()
        print(os.environ[PROGRESS_TTY_ENV], os.getpid() != int(sys.argv[4]))
        return 3

    sys.exit(run_guarded(body, "review", [rec], [out.parent]))
    """
)


def _guarded(tmp_path: Path, how: str) -> tuple[subprocess.CompletedProcess[bytes], Path]:
    rec, out = tmp_path / "bench.rrd", tmp_path / "out" / "bench.parquet"
    out.parent.mkdir()
    rec.write_bytes(b"")
    done = subprocess.run(
        [sys.executable, "-c", ABORTING, str(rec), str(out), how, str(os.getpid())],
        capture_output=True,  # bytes: a progress bar's carriage returns as they are
        timeout=60,
        env=ENV,
        check=False,
    )
    return done, out


def test_an_abort_of_the_reader_is_one_line_naming_the_file_and_leaves_no_half_file(
    tmp_path: Path,
) -> None:
    done, out = _guarded(tmp_path, "abort")
    assert done.returncode == 2, done.stderr
    before, refusal = done.stderr.decode().split("20%\r")
    assert before == "piezoviz: warning: before\n10%\r"
    assert refusal.strip() == (
        f"piezoviz review: cannot read {tmp_path / 'bench.rrd'}: it is damaged (rerun's reader "
        "failed: the offset of the new Buffer cannot exceed the existing length)"
    )
    assert b"backtrace" not in done.stderr
    assert list(out.parent.iterdir()) == []


def test_a_child_that_ends_by_itself_gives_its_exit_code_and_output(tmp_path: Path) -> None:
    done, out = _guarded(tmp_path, "end")
    assert done.returncode == 3, done.stderr
    assert done.stdout == b"0 True\n"  # not at a terminal; run in another process
    assert done.stderr == b"piezoviz: warning: before\n10%\r20%\r"
    assert len(list(out.parent.iterdir())) == 1  # what ends by itself is its own to clean
