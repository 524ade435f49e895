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
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Final

from piezoviz.errors import UsageError
from piezoviz.viz.eventstream import Progress
from piezoviz.viz.rrdfile import check_recording
from piezoviz.viz.tables import Written

FORMATS: Final = ("csv", "parquet", "mcap")


def _atomic(out: Path, write: Callable[[Path], Written]) -> Written:
    """Write through a temporary file beside ``out``: a failure leaves no half file.

    An output that cannot be written (a read-only directory, a full disk) is one
    :class:`UsageError` naming it, not a traceback.
    """
    try:
        fd, name = tempfile.mkstemp(
            dir=out.parent if str(out.parent) else ".", prefix=f".{out.name}."
        )
    except OSError as exc:
        raise UsageError(f"piezoviz export: cannot write {out}: {exc.strerror}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        written = write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o666 & ~umask)  # as an ordinary new file (mkstemp made it owner-only)
        os.replace(tmp, out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UsageError(f"piezoviz export: cannot write {out}: {exc.strerror}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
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
    if target.is_dir():
        raise UsageError(f"piezoviz export: the output {target} is a directory: name a file")
    if not (target.parent if str(target.parent) else Path(".")).is_dir():
        raise UsageError(f"piezoviz export: no such directory for the output: {target.parent}")
    if fmt == "mcap":
        from piezoviz.viz.mcap_export import write_mcap

        written = _atomic(target, lambda tmp: write_mcap(path, tmp, progress))
    else:
        from piezoviz.viz.tables import write_events

        written = _atomic(target, lambda tmp: write_events(path, tmp, fmt, progress))
    return target, written
