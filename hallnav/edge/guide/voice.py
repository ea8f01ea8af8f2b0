"""The robot's voice: espeak-ng speaking the guide's lines, on the speaker or into WAV files.

espeak-ng (Debian package ``espeak-ng``; ``./run setup`` installs it where it may) is a
small formant synthesiser that runs offline on a Jetson's CPU in a few milliseconds per
line, with many languages. Speaking happens on a thread of its own so the edge loop
never waits for it: the loop hands a line over and goes on. A line of the most urgent
kind (a stop) cuts off the line being spoken; otherwise lines are spoken in turn and, if
the person would fall behind, the older waiting ones are dropped.

``wav_dir`` writes every line to ``<wav_dir>/<seq>-<kind>.wav`` instead of playing it
(a recording of a run, and what the tests listen to); each file is written under a
temporary name and renamed, so a file that is there is whole.
"""

from __future__ import annotations

import logging
import os
import queue
import shutil
import subprocess
import threading
from pathlib import Path

from hallnav.shared.messages import Announcement

log = logging.getLogger(__name__)
WAITING_MAX = 3   # lines waiting to be spoken; more and the oldest go


class VoiceError(RuntimeError):
    pass


def find_espeak(program: str = "espeak-ng") -> str:
    """The espeak-ng executable's path; VoiceError naming what to install when it is missing."""
    path = shutil.which(program)
    if path is None:
        raise VoiceError(f"guide.voice needs {program!r}, which is not on PATH "
                         "(Debian: apt-get install espeak-ng; or set guide.voice: none)")
    return path


class EspeakVoice:
    """Speaks ``Announcement``s with espeak-ng; ``say`` never blocks."""

    def __init__(self, voice: str = "en", words_per_min: int = 160, wav_dir: str | Path | None = None,
                 program: str = "espeak-ng") -> None:
        self.program = find_espeak(program)
        self.voice = voice
        self.words_per_min = int(words_per_min)
        self.wav_dir = Path(wav_dir) if wav_dir else None
        if self.wav_dir is not None:
            self.wav_dir.mkdir(parents=True, exist_ok=True)
        self.spoken = 0
        self.failed = 0
        self.written: list[Path] = []
        self._queue: queue.Queue[Announcement | None] = queue.Queue()
        self._current: subprocess.Popen | None = None
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="voice", daemon=True)
        self._thread.start()

    def say(self, line: Announcement) -> None:
        if line.kind == "stop":   # now, not after what is being said
            self._drain()
            with self._lock:
                if self._current is not None and self._current.poll() is None:
                    self._current.terminate()
        elif self._queue.qsize() >= WAITING_MAX:
            self._drain(keep=WAITING_MAX - 1)
        self._queue.put(line)

    def _drain(self, keep: int = 0) -> None:
        kept = []
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            if item is not None:
                kept.append(item)
        for item in kept[len(kept) - keep:] if keep else ():
            self._queue.put(item)

    def _argv(self, line: Announcement) -> tuple[list[str], Path | None]:
        argv = [self.program, "-v", self.voice, "-s", str(self.words_per_min)]
        if self.wav_dir is None:
            return argv + ["--", line.text], None
        tmp = self.wav_dir / f".{line.seq:06d}-{line.kind}.wav.tmp"
        return argv + ["-w", str(tmp), "--", line.text], tmp

    def _run(self) -> None:
        while True:
            line = self._queue.get()
            if line is None:
                return
            argv, tmp = self._argv(line)
            try:
                with self._lock:
                    self._current = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
                _, err = self._current.communicate(timeout=30)
                rc = self._current.returncode
            except (OSError, subprocess.TimeoutExpired) as exc:
                rc, err = -1, str(exc).encode()
                if self._current is not None:
                    self._current.kill()
            if rc != 0:
                if rc != -15:   # -15: cut off by a stop, as it should be
                    self.failed += 1
                    log.warning("espeak-ng failed (exit %s) on %r: %s", rc, line.text,
                                err.decode(errors="replace")[-200:])
                if tmp is not None:
                    tmp.unlink(missing_ok=True)
                continue
            self.spoken += 1
            if tmp is not None:
                final = tmp.with_name(tmp.name[1:].removesuffix(".tmp"))
                os.replace(tmp, final)
                self.written.append(final)

    def close(self, timeout: float = 30.0) -> None:
        """Say what waits, then stop the thread."""
        self._queue.put(None)
        self._thread.join(timeout)

