"""The rerun sink options: parsing, defaults, and refusals that say what to do."""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
from viz_helpers import ENV, PIEZOVIZ

from piezoviz.errors import UsageError
from piezoviz.options.sinks import add_sink_arguments, sink_from_args
from piezoviz.options.transport import add_transport_arguments
from piezoviz.ports import free_port
from piezoviz.viz import scene, sinks
from piezoviz.viz.sinks import SinkSpec


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message)


def _parse(*argv: str, default_save: str | None = None, zenoh_first: bool = False) -> SinkSpec:
    parser = _Parser()
    if zenoh_first:
        add_transport_arguments(parser)
    add_sink_arguments(parser, default_save=default_save)
    if not zenoh_first:
        add_transport_arguments(parser)
    return sink_from_args(parser.parse_args(list(argv)), default_save=default_save)


def test_no_sink_is_an_empty_spec_unless_a_default_file_is_given() -> None:
    assert not _parse()
    assert _parse(default_save="piezo-demo.rrd").save == Path("piezo-demo.rrd")
    # Any sink asked for replaces the default file.
    spec = _parse("--rerun-connect", default_save="piezo-demo.rrd")
    assert spec.save is None
    assert spec.connect == sinks.DEFAULT_CONNECT


def test_connect_takes_a_port_or_a_proxy_url() -> None:
    assert _parse("--rerun-connect", "9999").connect == "rerun+http://127.0.0.1:9999/proxy"
    url = "rerun+http://127.0.0.1:1234/proxy"
    assert _parse("--rerun-connect", url).connect == url
    with pytest.raises(UsageError, match="bad viewer URL"):
        _parse("--rerun-connect", "http://example.com/")


def test_rerun_connect_is_the_spelling_whatever_the_order_of_the_groups() -> None:
    url = "rerun+http://127.0.0.1:1234/proxy"
    assert _parse("--rerun-connect", url, zenoh_first=True).connect == url
    assert _parse("--rerun-connect", url).connect == url
    # --connect is zenoh's, in either order: never the viewer's
    endpoint = "tcp/127.0.0.1:1"
    for zenoh_first in (False, True):
        assert not _parse("--connect", endpoint, zenoh_first=zenoh_first)


def test_save_must_be_an_rrd_in_an_existing_directory(tmp_path: Path) -> None:
    assert _parse("--save", str(tmp_path / "a.rrd")).save == tmp_path / "a.rrd"
    with pytest.raises(UsageError, match=r"must end in \.rrd"):
        _parse("--save", str(tmp_path / "a.csv"))
    with pytest.raises(UsageError, match="no such directory"):
        _parse("--save", str(tmp_path / "missing" / "a.rrd"))


def test_spawn_without_a_display_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert not sinks.has_display()
    with pytest.raises(UsageError, match="--serve-web"):
        _parse("--spawn")
    monkeypatch.setenv("DISPLAY", ":0")
    assert _parse("--spawn").spawn


def test_the_spec_says_where_the_recording_goes(tmp_path: Path) -> None:
    spec = SinkSpec(save=tmp_path / "x.rrd", serve_web=True)
    assert "x.rrd" in spec.describe()
    assert "web viewer" in spec.describe()
    assert SinkSpec().describe() == "nowhere"


def test_a_runs_recording_settings_come_typed_from_its_options(tmp_path: Path) -> None:
    from piezoviz.commands import run as run_command
    from piezoviz.viz.runlog import RecordingSettings

    def recording_from_args(args: argparse.Namespace) -> RecordingSettings:
        return run_command.settings_from_args(args).recording

    parser = _Parser()
    run_command.add_arguments(parser)
    base = ["--curve", "x**2", "--x0", "-1", "--x-end", "1", "--save", str(tmp_path / "r.rrd")]
    paced = recording_from_args(parser.parse_args([*base, "--speed", "45", "2.5"]))
    assert (paced.turn_rate, paced.speed) == (45.0, 2.5)
    assert paced.sinks == SinkSpec(save=tmp_path / "r.rrd")
    assert paced.transport == "zenoh"
    assert paced.curve is not None
    assert paced.curve.label == "y = x**2"
    unpaced = recording_from_args(parser.parse_args([*base, "--transport", "loopback"]))
    assert (unpaced.turn_rate, unpaced.speed) == (scene.NOMINAL_TURN_RATE, scene.NOMINAL_SPEED)
    assert unpaced.transport == "loopback"
    with pytest.raises(dataclasses.FrozenInstanceError):
        unpaced.speed = 1.0  # type: ignore[misc]


@pytest.mark.slow
def test_the_sink_modules_do_not_import_rerun_until_a_sink_opens() -> None:
    code = (
        "import sys, piezoviz.viz.sinks, piezoviz.options.sinks, piezoviz.viz.runlog;"
        "print('rerun' in sys.modules)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"


@pytest.mark.slow
@pytest.mark.parametrize(("given", "taken"), [(None, "system"), ("mimalloc", "mimalloc")])
def test_a_long_running_recorder_has_pyarrow_use_the_system_allocator(
    given: str | None, taken: str
) -> None:
    """pyarrow's buffers go to the system allocator unless the environment chooses."""
    env = {k: v for k, v in ENV.items() if k != sinks.ARROW_POOL_ENV}
    if given is not None:
        env[sinks.ARROW_POOL_ENV] = given
    code = (
        "from piezoviz.viz.sinks import return_freed_memory_at_once as free;"
        "free(); import pyarrow; print(pyarrow.default_memory_pool().backend_name)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == taken


@pytest.mark.slow
@pytest.mark.parametrize(("given", "taken"), [(None, "0"), ("250", "250")])
def test_a_monitor_has_reruns_allocator_return_freed_memory_at_once(
    tmp_path: Path, given: str | None, taken: str
) -> None:
    """mimalloc (rerun's allocator) prints the options it took with MIMALLOC_VERBOSE=1:
    the monitor sets the purge delay to 0 unless the environment already sets one."""
    env = {k: v for k, v in ENV.items() if k != sinks.PURGE_DELAY_ENV}
    env["MIMALLOC_VERBOSE"] = "1"
    if given is not None:
        env[sinks.PURGE_DELAY_ENV] = given
    listen = ["--listen", f"tcp/127.0.0.1:{free_port()}"]
    done = subprocess.run(
        [*PIEZOVIZ, "monitor", "--save", str(tmp_path / "m.rrd"), "--duration", "0.2", *listen],
        check=False,
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert f"option 'purge_delay': {taken} " in done.stderr
