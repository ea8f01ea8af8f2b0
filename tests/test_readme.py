"""The manual's shell lines work: every ```sh line of README.md and of the how-to docs.

Each line is a real subprocess from the repository root, with the venv's
``hallnav`` first on PATH. Lines that are safe and quick run as written and
must exit 0: ``hallnav ... --help``, ``hallnav map check``, ``hallnav map render``
(its ``-o`` moved into a temporary folder) and ``hallnav route``. Every other
``hallnav`` line (services, demo, training, recording) is not run; its
subcommand must exist (``hallnav SUBCOMMAND --help`` exits 0) and every long
option it uses must be in that help. Lines that do not start with ``hallnav``
(``./run``, ``sudo``, ``pip``, ``labelme``) are not checked here.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "docs/robot-bringup.md", "docs/your-building.md", "docs/dashboard.md", "docs/guidance.md")
BIN = Path(sys.executable).parent
ENV = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
ENV.pop("HALLNAV_PROFILE", None)  # the lines say what they mean; the caller's default must not change them
TIMEOUT_S = 30


@dataclass(frozen=True)
class ShellLine:
    doc: str
    lineno: int
    text: str

    @property
    def words(self) -> list[str]:
        words = shlex.split(self.text, comments=True)
        while words and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*=.*", words[0]):
            words = words[1:]  # VAR=value prefixes
        if words and words[-1] == "&":
            words = words[:-1]
        return words

    def __str__(self) -> str:
        return f"{self.doc}:{self.lineno}: {' '.join(self.words)}"


def sh_lines(doc: str) -> list[ShellLine]:
    """The commands of every ```sh block of ``doc``, backslash continuations joined."""
    out: list[ShellLine] = []
    in_sh, pending, start = False, "", 0
    for n, line in enumerate((ROOT / doc).read_text().splitlines(), 1):
        fence = line.strip()
        if fence.startswith("```"):
            in_sh = not in_sh and fence[3:].strip() == "sh"
            continue
        if not in_sh:
            continue
        if not pending:
            start = n
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        text = (pending + line).strip()
        pending = ""
        if text and not text.startswith("#"):
            out.append(ShellLine(doc, start, text))
    return out


ALL_LINES = [line for doc in DOCS for line in sh_lines(doc)]
HALLNAV_LINES = [line for line in ALL_LINES if line.words[:1] == ["hallnav"]]


def run(args: list[str], cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=TIMEOUT_S)


@cache
def help_of(path: tuple[str, ...]) -> subprocess.CompletedProcess:
    return run(["hallnav", *path, "--help"])


def subcommand(words: list[str]) -> tuple[str, ...]:
    """The longest prefix of ``words[1:]`` that ``hallnav`` takes as (sub)commands, e.g. ('edge', 'eval-routes')."""
    path: tuple[str, ...] = ()
    for word in words[1:]:
        if word.startswith("-"):
            break
        trial = (*path, word)
        result = help_of(trial)
        if result.returncode != 0 or not result.stdout.startswith("usage: hallnav " + " ".join(trial)):
            break
        path = trial
    return path


def runnable(path: tuple[str, ...], words: list[str]) -> bool:
    """Safe and quick: help, map check/render, route."""
    return "--help" in words or "-h" in words or path in {("map", "check"), ("map", "render"), ("route",)}


def retarget_output(words: list[str], tmp: Path) -> list[str]:
    """``-o FILE`` / ``--output FILE`` into ``tmp``; ``map render`` without one writes there too."""
    out = list(words)
    for i, word in enumerate(out[:-1]):
        if word in ("-o", "--output"):
            out[i + 1] = str(tmp / Path(out[i + 1]).name)
            return out
    return [*out, "-o", str(tmp / "map.png")]


@pytest.mark.parametrize("line", HALLNAV_LINES, ids=str)
def test_hallnav_line(line: ShellLine, tmp_path: Path):
    words = line.words
    path = subcommand(words)
    assert path, f"{line}: 'hallnav {words[1] if len(words) > 1 else ''}' is not a hallnav command"
    if runnable(path, words):
        if path == ("map", "render"):
            words = retarget_output(words, tmp_path)
        result = run(words)
        assert result.returncode == 0, f"{line}\nexit {result.returncode}\n{result.stdout}\n{result.stderr}"
        if path == ("map", "render"):
            assert list(tmp_path.iterdir()), f"{line}: wrote no image"
        return
    helptext = help_of(path)
    assert helptext.returncode == 0, f"{line}: hallnav {' '.join(path)} --help failed:\n{helptext.stderr}"
    for word in words:
        option = word.split("=", 1)[0]
        if option.startswith("--"):
            assert re.search(rf"(?<![\w-]){re.escape(option)}(?![\w-])", helptext.stdout), (
                f"{line}: 'hallnav {' '.join(path)}' has no option {option}")


def test_every_doc_has_shell_lines():
    for doc in DOCS:
        assert sh_lines(doc), f"{doc} has no ```sh lines"


def test_readme_keeps_the_two_commands():
    """CI runs the README's test command; the demo command is the first thing a reader types."""
    texts = [line.text.split("#", 1)[0].strip() for line in sh_lines("README.md")]
    assert "./run demo" in texts and "./run test" in texts
    assert os.access(ROOT / "run", os.X_OK)


def test_readme_is_a_manual():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 300, "README.md is the user's manual: at most 300 lines (the rest: docs/)"
    assert not re.search(r"\b(I|we) (did not|tried|measured)\b|the issue'?s?\b", text)
    for link in re.findall(r"\]\(((?:docs|deploy)/[^)#]+)", text):
        assert (ROOT / link).exists(), f"README.md links to {link}, which does not exist"


def python_blocks(doc: str) -> list[str]:
    blocks, current = [], None
    for line in (ROOT / doc).read_text().splitlines():
        fence = line.strip()
        if fence.startswith("```"):
            if current is not None:
                blocks.append("\n".join(current))
                current = None
            elif fence[3:].strip() == "python":
                current = []
            continue
        if current is not None:
            current.append(line)
    return blocks


def test_python_examples_compile():
    for doc in DOCS:
        for i, block in enumerate(python_blocks(doc)):
            compile(block, f"{doc} python block {i}", "exec")


def test_the_dashboard_example_reads_telemetry_through_the_shipped_router(port):
    """The manual's ten-line client (docs/dashboard.md), as printed, logs in as 'dashboard' and receives telemetry."""
    import json
    import socket
    import threading
    import time

    import zenoh

    example = next(b for b in python_blocks("docs/dashboard.md") if "hallnav/*/telemetry/**" in b)
    assert "import hallnav" not in example and "from hallnav" not in example
    assert len([line for line in example.splitlines() if line.strip()]) <= 10
    assert "tcp/127.0.0.1:7447" in example
    endpoint = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen(["hallnav", "router", "--listen", endpoint], cwd=ROOT, env=ENV,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    client = None
    try:
        deadline = time.monotonic() + 20
        while True:
            assert router.poll() is None, f"router exited: {router.stderr.read()}"
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "router did not listen"
                time.sleep(0.1)
        client = subprocess.Popen([sys.executable, "-c", example.replace("tcp/127.0.0.1:7447", endpoint)],
                                  cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.append(client.stdout.readline()), daemon=True)
        reader.start()
        conf = zenoh.Config.from_file(str(ROOT / "deploy/zenoh/offboard.json5"))
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        with zenoh.open(conf) as offboard:
            deadline = time.monotonic() + 20
            while reader.is_alive() and time.monotonic() < deadline and client.poll() is None:
                offboard.put("hallnav/r1/telemetry/pose", json.dumps({"hallway": 3}),
                             encoding=zenoh.Encoding.APPLICATION_JSON)
                reader.join(0.2)
        assert lines and lines[0].startswith("hallnav/r1/telemetry/pose"), (
            f"the example printed {lines!r}; stderr: {client.stderr.read() if client.poll() is not None else ''}")
        assert "'hallway': 3" in lines[0]
    finally:
        for proc in (client, router):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
