"""A screen of its own for rerun's native viewer: Debian's Xvfb, for the tests and the
live-view benchmark (``benchmarks/bench_live_view.py``)."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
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


def fill_screen(display: str, size: tuple[int, int]) -> int:
    """Move every top-level window of ``display`` to (0, 0) at ``size``, as a window manager
    would maximise it (Xvfb has none, and a native viewer opens at 800 × 600 there); how many
    it moved.  Windows of a pixel (a toolkit's hidden helpers) are left.  Through Xlib itself
    (libX11, which Xvfb depends on)."""
    x11 = ctypes.CDLL(ctypes.util.find_library("X11") or "libX11.so.6")
    windows = ctypes.POINTER(ctypes.c_ulong)
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x11.XDefaultRootWindow.restype = ctypes.c_ulong
    x11.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
    x11.XQueryTree.argtypes = [ctypes.c_void_p, ctypes.c_ulong, windows, windows,
                               ctypes.POINTER(windows), ctypes.POINTER(ctypes.c_uint)]  # fmt: skip
    x11.XMoveResizeWindow.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_int,
                                      ctypes.c_int, ctypes.c_uint, ctypes.c_uint]  # fmt: skip
    x11.XGetGeometry.argtypes = [ctypes.c_void_p, ctypes.c_ulong, windows,
                                 *[ctypes.POINTER(ctypes.c_int)] * 2,
                                 *[ctypes.POINTER(ctypes.c_uint)] * 4]  # fmt: skip
    x11.XFree.argtypes = [ctypes.c_void_p]
    x11.XSync.argtypes = [ctypes.c_void_p, ctypes.c_int]
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    dpy = x11.XOpenDisplay(display.encode())
    if not dpy:
        raise RuntimeError(f"cannot open the X display {display}")
    try:
        root, parent, children, count = (
            ctypes.c_ulong(),
            ctypes.c_ulong(),
            windows(),
            ctypes.c_uint(),
        )
        x11.XQueryTree(dpy, x11.XDefaultRootWindow(dpy), ctypes.byref(root), ctypes.byref(parent),
                       ctypes.byref(children), ctypes.byref(count))  # fmt: skip
        ids = [children[i] for i in range(count.value)]
        if children:
            x11.XFree(children)
        moved = 0
        for window in ids:
            at, (width, height, border, depth) = ctypes.c_int(), [ctypes.c_uint() for _ in range(4)]
            x11.XGetGeometry(dpy, window, ctypes.byref(root), ctypes.byref(at), ctypes.byref(at),
                             ctypes.byref(width), ctypes.byref(height), ctypes.byref(border),
                             ctypes.byref(depth))  # fmt: skip
            if width.value > 1 and height.value > 1:
                x11.XMoveResizeWindow(dpy, window, 0, 0, size[0], size[1])
                moved += 1
        x11.XSync(dpy, 0)
        return moved
    finally:
        x11.XCloseDisplay(dpy)
