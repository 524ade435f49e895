"""Export a recording's step events where its users already work: CSV, Parquet, MCAP.

:func:`export` checks the names, then streams the recording into the format's
writer: :mod:`piezoviz.viz.tables` (a row per event, CSV or Parquet) or
:mod:`piezoviz.viz.mcap_export` (Foxglove's schemas in an MCAP file).  The
output is written through a temporary file beside it and renamed when whole,
so an export that fails, or is interrupted, leaves no file under the output's
name.
"""

from __future__ import annotations

import os
import signal
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Final

from piezoviz.childguard import PARTIAL_SUFFIX, partial_prefix
from piezoviz.errors import UsageError
from piezoviz.viz.eventstream import Progress
from piezoviz.viz.rrdfile import check_recording
from piezoviz.viz.tables import Written
from piezoviz.writable import unwritable

FORMATS: Final = ("csv", "parquet", "mcap")
_STOPS: Final = {signal.SIGINT, signal.SIGTERM}


def _atomic(out: Path, write: Callable[[Path], Written]) -> Written:
    """Write through a temporary file beside ``out``: a failure leaves no half file.

    An output that cannot be written (a read-only directory, a full disk) is one
    :class:`UsageError` naming it, not a traceback.  Ctrl-C and SIGTERM wait while the
    temporary file is made, so that once it is there, they remove it.
    """
    held = signal.pthread_sigmask(signal.SIG_BLOCK, _STOPS)
    tmp: Path | None = None
    try:
        fd, name = tempfile.mkstemp(
            dir=out.parent if str(out.parent) else ".",
            prefix=partial_prefix(out),
            suffix=PARTIAL_SUFFIX,
        )
        os.close(fd)
        tmp = Path(name)
        signal.pthread_sigmask(signal.SIG_SETMASK, held)  # a signal held raises here
        written = write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o666 & ~umask)  # as an ordinary new file (mkstemp made it owner-only)
        os.replace(tmp, out)
    except OSError as exc:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise UsageError(f"piezoviz export: cannot write {out}: {exc.strerror}") from None
    except BaseException:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        raise
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)
    return written


def default_output(path: Path, fmt: str) -> Path:
    """``FILE.rrd`` → ``FILE.<fmt>`` beside it."""
    return path.with_suffix("." + fmt)


def export(
    path: str | Path,
    fmt: str,
    out: str | Path | None = None,
    progress: Progress | None = None,
) -> tuple[Path, Written]:
    """Export the recording at ``path`` as ``fmt`` to ``out`` (default beside it);
    ``progress`` is told of every batch of events written (their number)."""
    path = Path(path)
    if fmt not in FORMATS:
        raise UsageError(
            f"piezoviz export: unknown format {fmt!r}: use one of {', '.join(FORMATS)}"
        )
    check_recording(path)  # first: `export .` has no name to put the format's suffix on
    target = Path(out) if out is not None else default_output(path, fmt)
    if target.exists() and target.resolve() == path.resolve():
        raise UsageError(f"piezoviz export: the output {target} is the recording itself")
    why = unwritable(target)
    if why:
        raise UsageError(f"piezoviz export: cannot write {target}: {why}")

    def write(tmp: Path) -> Written:
        if fmt == "mcap":
            from piezoviz.viz.mcap_export import write_mcap

            written = write_mcap(path, tmp, progress)
        else:
            from piezoviz.viz.tables import write_events

            written = write_events(path, tmp, fmt, progress)
        if written.rows == 0:  # another program's recording, or one cut before any step
            why = f" ({written.warning})" if written.warning else ""
            raise UsageError(
                f"piezoviz export: {path} holds no step event of a run{why}: nothing to export"
            )
        return written

    return target, _atomic(target, write)
