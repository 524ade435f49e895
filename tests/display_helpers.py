"""A screen of its own for rerun's native viewer: Debian's Xvfb, for the tests and the
live-view benchmark (``benchmarks/bench_live_view.py``)."""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Final

#: How long Xvfb may take to serve its display (s).
XVFB_START_S: Final = 30.0
#: Mesa's software Vulkan driver (lavapipe), as Debian's ``mesa-vulkan-drivers`` installs it.
LAVAPIPE_ICD: Final = Path("/usr/share/vulkan/icd.d/lvp_icd.x86_64.json")


def has_xvfb() -> bool:
    return shutil.which("Xvfb") is not None


def native_viewer_missing() -> str | None:
    """What this machine lacks to run rerun's native viewer on an Xvfb screen (None: nothing)."""
    if not has_xvfb():
        return "no Xvfb (apt-get install xvfb)"
    if not LAVAPIPE_ICD.exists():
        return "no software Vulkan (apt-get install mesa-vulkan-drivers)"
    return None


@contextlib.contextmanager
def xvfb(size: tuple[int, int]) -> Iterator[dict[str, str]]:
    """An X server of its own (Debian's Xvfb) and the environment a native viewer needs on
    it: mesa's software Vulkan (lavapipe; its GL driver lacks a texture format rerun needs)."""
    ready, announce = os.pipe()  # Xvfb writes its display number there once it serves
    server = subprocess.Popen(
        ["Xvfb", "-displayfd", str(announce), "-screen", "0", f"{size[0]}x{size[1]}x24",
         "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        pass_fds=(announce,),
    )  # fmt: skip
    os.close(announce)
    runtime = tempfile.TemporaryDirectory(prefix="piezoviz-xdg-")
    try:
        if not select.select([ready], [], [], XVFB_START_S)[0]:
            raise RuntimeError(f"Xvfb did not start in {XVFB_START_S:.0f} s")
        display = os.read(ready, 32).decode().strip()
        if not display:
            raise RuntimeError("Xvfb did not start")
        os.chmod(runtime.name, 0o700)
        yield {"DISPLAY": f":{display}", "WGPU_BACKEND": "vulkan", "XDG_RUNTIME_DIR": runtime.name}
    finally:
        os.close(ready)
        server.terminate()
        server.wait(10)
        runtime.cleanup()
