"""File arguments, checked while parsing: a name that is there (or may be written)."""

from __future__ import annotations

import argparse
from pathlib import Path

from piezoviz.writable import unwritable


def file_name(text: str) -> Path:
    """argparse type: a file or directory name, not empty (``''`` would mean ``.``)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a file name, not {text!r}")
    return Path(text)


def recording_file(text: str) -> Path:
    """argparse type: a recording to read (a file; its content says whether it is one)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a recording file (.rrd), not {text!r}")
    found = Path(text)
    if found.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory, not a recording (.rrd)")
    if not found.is_file():
        raise argparse.ArgumentTypeError(f"no such recording: {text}")
    return found


def output_file(text: str) -> Path:
    """argparse type: a file to write, refused now if it cannot be (:func:`unwritable`)."""
    return checked_output(file_name(text))


def output_dir(text: str) -> Path:
    """argparse type: a directory to write files into (made if missing), refused now if
    no file can be written there."""
    path = file_name(text)
    why = unwritable(path, directory=True)
    if why:
        raise argparse.ArgumentTypeError(f"cannot write in {path}: {why}")
    return path


def checked_output(path: Path) -> Path:
    """``path``, or ``argparse.ArgumentTypeError`` saying why it cannot be written."""
    why = unwritable(path)
    if why:
        raise argparse.ArgumentTypeError(f"cannot write {path}: {why}")
    return path
