"""The repository's layering and hygiene, read from its sources.

Imports flow one way: ``piezoviz`` → ``transports`` → ``planner``; inside
``piezoviz`` the command line (``cli.py``, ``__main__.py``, ``commands/``,
``options/``) sits above a library that never imports it; ``planner`` is pure
(the standard library and numpy).  Every import counts: at the top, inside a
function (lazy) or under ``TYPE_CHECKING``.  And no committed file names a path
of a developer's machine.  The protocol's words (roles, board statuses) are its
enums', spelt out only in ``transports/protocol.py``.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Final

import pytest

from transports.protocol import Role, Status

ROOT = Path(__file__).resolve().parent.parent
CLI_MODULES = re.compile(r"^piezoviz\.(cli|__main__|commands|options)(\.|$)")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(source: str, module: str, *, package: bool = False) -> Iterator[tuple[int, str]]:
    """(line, module) of every import in ``source``, relative ones resolved, and of every
    string that names a module of the command line (an ``importlib`` target)."""
    base = module.split(".") if package else module.split(".")[:-1]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                head = base[: len(base) - node.level + 1]
                target = ".".join([*head, node.module] if node.module else head)
            else:
                target = node.module or ""
            yield node.lineno, target
            for alias in node.names:  # `from piezoviz import commands` imports a module too
                yield node.lineno, f"{target}.{alias.name}"
        elif (
            isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and CLI_MODULES.match(node.value)
            and re.fullmatch(r"[\w.]+", node.value)
        ):
            yield node.lineno, node.value


def sources(package: str) -> Iterator[tuple[Path, str]]:
    for path in sorted((ROOT / package).rglob("*.py")):
        yield path, module_name(path)


def is_cli(module: str) -> bool:
    return bool(CLI_MODULES.match(module))


def is_library(module: str) -> bool:
    return module.split(".", maxsplit=1)[0] == "piezoviz" and not is_cli(module)


def violations(package: str, forbidden: object) -> list[str]:
    """``path:line imports module`` for each import in ``package`` that ``forbidden`` names."""
    assert callable(forbidden)
    found = []
    for path, module in sources(package):
        if package == "piezoviz" and not is_library(module):
            continue
        text = path.read_text(encoding="utf-8")
        for line, target in imports(text, module, package=path.name == "__init__.py"):
            if forbidden(target):
                found.append(f"{path.relative_to(ROOT)}:{line} imports {target}")
    return found


def top(target: str) -> str:
    return target.split(".", maxsplit=1)[0]


def test_the_library_imports_nothing_of_the_command_line() -> None:
    assert violations("piezoviz", is_cli) == []


def test_the_examples_use_the_library_not_the_command_line() -> None:
    assert violations("examples", is_cli) == []


def test_the_benchmarks_use_the_library_not_the_command_line() -> None:
    assert violations("benchmarks", is_cli) == []


def test_transports_import_nothing_of_piezoviz() -> None:
    assert violations("transports", lambda t: top(t) == "piezoviz") == []


def test_the_planner_is_pure_the_standard_library_and_numpy() -> None:
    allowed = {"planner", "numpy", "__future__", *sys.stdlib_module_names}
    assert violations("planner", lambda t: top(t) not in allowed) == []


def test_the_import_reader_sees_lazy_relative_and_string_imports() -> None:
    source = (
        "import piezoviz.options.curve\n"
        "def f():\n"
        "    from ..commands import run\n"
        "    from . import sinks\n"
        "    importlib.import_module('piezoviz.cli')\n"
        "    return 'see piezoviz.commands.run for more'\n"
    )
    found = [t for _, t in imports(source, "piezoviz.viz.runlog")]
    assert "piezoviz.options.curve" in found
    assert "piezoviz.commands.run" in found
    assert "piezoviz.viz.sinks" in found
    assert "piezoviz.cli" in found
    assert not any(" " in t for t in found)  # prose naming a module is not an import
    assert [t for _, t in imports("from . import sinks\n", "piezoviz.viz", package=True)] == [
        "piezoviz.viz",
        "piezoviz.viz.sinks",
    ]
    assert is_cli("piezoviz.commands.run")
    assert is_cli("piezoviz.cli")
    assert not is_cli("piezoviz.closedloop")
    assert not is_library("piezoviz.options.sinks")
    assert is_library("piezoviz.viz.sinks")


# -- the protocol's words ---------------------------------------------------------------------

#: What a role or a board status is spelt as on the wire: the library names them by their
#: enums (``Role.BOARD``), never by these strings.
PROTOCOL_WORDS: Final = frozenset(member.value for member in (*Role, *Status))
PROTOCOL_MODULE: Final = ROOT / "transports" / "protocol.py"


def _words(node: ast.expr) -> Iterator[str]:
    """The protocol words ``node`` spells out: a string, or one inside a tuple, list or set."""
    items = node.elts if isinstance(node, ast.Tuple | ast.List | ast.Set) else [node]
    for item in items:
        word = item.value if isinstance(item, ast.Constant) else None
        if isinstance(word, str) and word in PROTOCOL_WORDS:
            yield word


def protocol_literals(source: str) -> Iterator[tuple[int, str]]:
    """(line, word) of each role or status spelt as a string where the code compares it
    (``role == "board"``, ``status in ("idle", ...)``) or hands it to a call
    (``open_wire(wire, bench, "board")``)."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            for operand in (node.left, *node.comparators):
                yield from ((node.lineno, word) for word in _words(operand))
        elif isinstance(node, ast.Call):
            for arg in (*node.args, *(keyword.value for keyword in node.keywords)):
                if isinstance(arg, ast.Constant):
                    yield from ((node.lineno, word) for word in _words(arg))


@pytest.mark.slow
def test_the_library_names_roles_and_statuses_by_the_protocols_enums() -> None:
    found = []
    for package in ("planner", "transports", "piezoviz"):
        for path, _ in sources(package):
            if path == PROTOCOL_MODULE:
                continue
            for line, word in protocol_literals(path.read_text(encoding="utf-8")):
                found.append(f"{path.relative_to(ROOT)}:{line} spells {word!r}")
    assert found == []


@pytest.mark.parametrize(
    "source",
    [
        "if self.role == 'board': pass",
        "ok = msg.status in ('idle', 'moving')",
        "ok = 'monitor' != role",
        "t = open_wire(wire, bench, 'planner')",
        "t = ZenohTransport(bench, role='board')",
        "board.wait_for('starting')",
    ],
)
def test_a_spelt_out_role_or_status_is_found(source: str) -> None:
    assert [word for _, word in protocol_literals(source)] != []


@pytest.mark.parametrize(
    "source",
    [
        "if self.role == Role.BOARD: pass",
        "frame = encode({'board': board_id})",  # a signal's name, not a role
        "board = values['board']",
        "COMMANDS = {'board': ('piezoviz.commands.board', 'run a board')}",
        "print('the board stopped')",
    ],
)
def test_what_is_not_a_protocol_word_is_left_alone(source: str) -> None:
    assert list(protocol_literals(source)) == []


# -- paths of a developer's machine --------------------------------------------------------

#: An absolute path under a directory that holds a machine's users, checkouts or scratch
#: files, not preceded by what makes it part of a URL, an endpoint or a relative path
#: (``unixsock-stream//tmp/x.sock`` is a zenoh endpoint's own spelling).
MACHINE_PATH = re.compile(
    r"(?<![\w./~-])(?:/(?:work|home|root|tmp|Users|mnt|srv|opt|private/var|var/folders)/"
    r"|[A-Za-z]:\\(?:Users|work)\\)"
)


def committed_files() -> list[Path]:
    try:
        listed = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=60
        ).stdout
    except (OSError, subprocess.CalledProcessError):  # not a checkout (an unpacked sdist)
        skip = {".git", ".venv", "node_modules", "__pycache__", ".hypothesis"}
        return [
            p for p in ROOT.rglob("*") if p.is_file() and not skip & set(p.relative_to(ROOT).parts)
        ]
    return [ROOT / name for name in listed.decode().split("\0") if name]


def machine_paths(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if MACHINE_PATH.search(line)]


def test_no_committed_file_names_a_path_of_a_developers_machine() -> None:
    found = []
    for path in committed_files():
        if not path.is_file():  # deleted in the work tree, not yet committed
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:  # a binary file (a screenshot)
            continue
        found += [f"{path.relative_to(ROOT)}: {line}" for line in machine_paths(text)]
    assert found == []


@pytest.mark.parametrize(
    "line",
    [
        "see " + "/work" + "/wt/layers/piezoviz/board.py",
        "out = '" + "/tmp" + "/run.rrd'",
        "HOME=" + "/home" + "/alice/bench",
        "cd " + "/root" + "/piezoviz",
        "open(r'C:" + "\\Users" + "\\bob\\run.rrd')",
        "ssh bench:" + "/srv" + "/piezo",
    ],
)
def test_a_machine_path_is_found(line: str) -> None:
    assert machine_paths(line) == [line]


@pytest.mark.parametrize(
    "line",
    [
        "tcp/127.0.0.1:7447",
        "unixsock-stream/" + "/tmp" + "/zenoh.sock",
        "rerun+http://127.0.0.1:9876/proxy",
        "https://example.com" + "/home" + "/page",
        "application/msgpack;piezoviz.messages/1",
        "python-can's config (~/.canrc)",
        "tests/data" + "/tmp" + "/x",
    ],
)
def test_what_is_not_a_machine_path_is_left_alone(line: str) -> None:
    assert machine_paths(line) == []


@pytest.mark.slow
def test_no_test_module_imports_another_test_module() -> None:
    """Shared test code lives in ``tests/*_helpers.py``, never in a ``test_*.py`` file."""
    found = []
    for path in sorted((ROOT / "tests").glob("*.py")):
        for line, target in imports(path.read_text(encoding="utf-8"), path.stem):
            if top(target).startswith("test_"):
                found.append(f"tests/{path.name}:{line} imports {target}")
    assert found == []
