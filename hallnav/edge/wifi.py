"""WiFi on the robot: RSSI from the Linux wireless tools, the window format, and paper B's positioner.

Usage:
    from hallnav.edge.wifi import WifiConfig, WifiPositioner, WifiSource
    cfg = WifiConfig.from_dict({"interface": "wlan0", "access_points": {"ap-sw": "aa:bb:cc:dd:ee:01"}})
    with WifiSource(cfg) as wifi:                   # a thread runs `iw dev wlan0 scan` every 2 s
        times, rssi = wifi.window()                 # (W,), (A, W) dBm, NaN where an AP was not seen
    xy = WifiPositioner.load("models/wifi.npz").locate(rssi)

The source (``WifiSource``) runs ``iw dev IF scan`` (a fresh scan: root or
CAP_NET_ADMIN on ``iw``; it takes 1-3 s, so one every 2 s is the real rate) or
``iw dev IF scan dump`` (no privileges: the kernel's cached results, as fresh
as the last scan anyone triggered; readings whose ``last seen`` is older than
``max_age_ms`` count as not seen). ``parse_iw_scan`` reads that text into one
``Bss`` per ``BSS`` block; a block without a usable address or signal, a
truncated output or an error message is counted and skipped, never an
exception out of the source. Access points are named by the map's ids, each
configured as a BSSID or ``ssid:NAME`` (the strongest BSS with that SSID).

The window format (``RssiWindows``; ``write_windows`` / ``read_windows``) is
one ``.npz`` plus a JSON manifest: what the simulator writes
(``hallnav dataset wifi``), what a robot's recordings can be turned into, and
what ``hallnav train-wifi`` reads. RSSI is in dBm, NaN where an access point
was not seen, laid out (window, access point, scan) as paper B's 1D-CNN takes
it (channels = access points).

``WifiPositioner`` runs paper B's 1D-CNN exported as numpy weights
(``models/wifi.npz``, written by ``hallnav train-wifi``): dBm in (NaN where not
seen), metres out, no torch and no ONNX Runtime needed on the robot.
"""

from __future__ import annotations

import json
import logging
import math
import re
import subprocess
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hallnav.shared import atomic
from hallnav.shared.modelfile import ModelError

log = logging.getLogger(__name__)

WIFI_MODEL_FORMAT = "hallnav-wifi-model"
WINDOWS_FORMAT = "hallnav-wifi-windows"
WINDOWS_VERSION = 1
SIGNAL_RANGE_DBM = (-120.0, 0.0)  # anything outside is a driver's garbage, not a reading

# --- parsing `iw dev IF scan` --------------------------------------------------------------

_BSS = re.compile(r"^BSS ((?:[0-9A-Fa-f]{2}:){5}[0-9A-Fa-f]{2})\s*(?:\(on ([^)]*)\))?\s*(?:--\s*(\w+))?\s*$")
_SIGNAL = re.compile(r"^signal:\s*(-?\d+(?:\.\d+)?)\s*dBm$")
_FREQ = re.compile(r"^freq:\s*(\d+(?:\.\d+)?)$")
_LAST_SEEN = re.compile(r"^last seen:\s*(\d+)\s*ms ago$")
_SSID = re.compile(r"^SSID:\s?(.*)$")
_ESCAPE = re.compile(r"\\x([0-9A-Fa-f]{2})")


@dataclass(frozen=True)
class Bss:
    """One BSS (an access point's radio on one channel) of a scan."""

    bssid: str  # lower-case aa:bb:cc:dd:ee:ff
    ssid: str  # "" for a hidden network
    signal_dbm: float | None  # None where the block had no (readable) signal line
    freq_mhz: float | None = None
    last_seen_ms: int | None = None
    associated: bool = False


@dataclass
class ScanParse:
    """What ``parse_iw_scan`` made of one output: the readings and what it had to skip."""

    bss: list[Bss] = field(default_factory=list)
    skipped: int = 0  # blocks or lines that could not be read
    problems: list[str] = field(default_factory=list)  # one line each, the first few


def _ssid(raw: str) -> str:
    """iw prints non-printable SSID bytes as \\xNN; a hidden SSID is empty or all zero bytes."""
    data = _ESCAPE.sub(lambda m: chr(int(m.group(1), 16)), raw.strip()).encode("latin-1", "replace")
    if not data.strip(b"\x00"):
        return ""
    return data.decode("utf-8", "replace")


def parse_iw_scan(text: str, max_problems: int = 5) -> ScanParse:
    """Read ``iw dev IF scan`` (or ``scan dump``) output; never raises on any text."""
    out = ScanParse()

    def problem(msg: str) -> None:
        out.skipped += 1
        if len(out.problems) < max_problems:
            out.problems.append(msg)

    block: dict[str, Any] | None = None

    def close() -> None:
        if block is None:
            return
        if block["signal"] is None and not block["bad"]:
            problem(f"BSS {block['bssid']}: no signal line (truncated output or a driver without RSSI)")
        out.bss.append(Bss(block["bssid"], block["ssid"], block["signal"], block["freq"], block["seen"],
                           block["assoc"]))

    for n, line in enumerate(str(text).splitlines(), 1):
        if not line.strip():
            continue
        if not line[0].isspace():
            close()
            block = None
            m = _BSS.match(line.strip())
            if m:
                block = {"bssid": m.group(1).lower(), "ssid": "", "signal": None, "freq": None, "seen": None,
                         "assoc": m.group(3) == "associated", "ssid_seen": False, "indent": None, "bad": False}
            else:
                problem(f"line {n}: not a BSS header: {line.strip()[:60]!r}")
            continue
        if block is None:
            continue  # the body of a block whose header was bad
        # Only the block's own fields (its first line's indentation); the information elements nested
        # below them (RSN, HT, "SSID List") are ignored. Tabs or spaces, whichever the tool printed.
        indent = _indent(line)
        if block["indent"] is None:
            block["indent"] = indent
        if indent > block["indent"]:
            continue
        body = line.strip()
        if (m := _SIGNAL.match(body)) is not None:
            value = float(m.group(1))
            if SIGNAL_RANGE_DBM[0] <= value <= SIGNAL_RANGE_DBM[1]:
                block["signal"], block["bad"] = value, False
            else:
                block["bad"] = block["signal"] is None
                problem(f"line {n}: signal {value} dBm out of range {SIGNAL_RANGE_DBM}")
        elif body.startswith("signal:"):
            block["bad"] = block["signal"] is None
            problem(f"line {n}: unreadable signal {body[:40]!r}")
        elif (m := _FREQ.match(body)) is not None:
            block["freq"] = float(m.group(1))
        elif (m := _LAST_SEEN.match(body)) is not None:
            block["seen"] = int(m.group(1))
        elif not block["ssid_seen"] and (m := _SSID.match(body)) is not None:
            block["ssid"], block["ssid_seen"] = _ssid(m.group(1)), True
    close()
    return out


def _indent(line: str) -> int:
    """Width of a line's leading whitespace, tabs expanded to 8 columns."""
    expanded = line.expandtabs(8)
    return len(expanded) - len(expanded.lstrip())


# --- the source ----------------------------------------------------------------------------

MODES = ("scan", "dump")


@dataclass(frozen=True)
class WifiConfig:
    """Where the RSSI comes from, which access points to keep, and how often to scan."""

    access_points: Mapping[str, str]  # map access point id -> "aa:bb:cc:dd:ee:ff" or "ssid:NAME"
    interface: str = "wlan0"
    mode: str = "scan"  # "scan" (fresh, needs CAP_NET_ADMIN) or "dump" (cached results, no privileges)
    period_s: float = 2.0  # a real `iw scan` takes 1-3 s: one every 2 s
    timeout_s: float = 8.0  # a scan that takes longer is killed and counted
    window: int = 8  # scans kept (the positioner's input length)
    max_age_ms: int = 5000  # `scan dump` entries last seen longer ago are not readings
    iw: str = "iw"

    def __post_init__(self) -> None:
        if not isinstance(self.access_points, Mapping) or not self.access_points:
            raise ValueError("wifi.access_points: expected a mapping {ap_id: bssid or 'ssid:NAME'}, "
                             f"got {self.access_points!r}")
        for ap, target in self.access_points.items():
            if not isinstance(ap, str) or not ap:
                raise ValueError(f"wifi.access_points: access point id must be a name, got {ap!r}")
            if not isinstance(target, str) or not (_is_bssid(target) or (target.startswith("ssid:")
                                                                          and len(target) > 5)):
                raise ValueError(f"wifi.access_points.{ap}: expected a BSSID aa:bb:cc:dd:ee:ff or 'ssid:NAME', "
                                 f"got {target!r}")
        if not isinstance(self.interface, str) or not re.fullmatch(r"[A-Za-z0-9_.:-]{1,15}", self.interface):
            raise ValueError(f"wifi.interface: expected a network interface name like wlan0, got {self.interface!r}")
        if self.mode not in MODES:
            raise ValueError(f"wifi.mode: expected one of {', '.join(MODES)}, got {self.mode!r}")
        for name, lo in (("period_s", 0.05), ("timeout_s", 0.1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value < lo:
                raise ValueError(f"wifi.{name}: expected seconds >= {lo}, got {value!r}")
        if isinstance(self.window, bool) or not isinstance(self.window, int) or not 1 <= self.window <= 4096:
            raise ValueError(f"wifi.window: expected a number of scans 1..4096, got {self.window!r}")
        if isinstance(self.max_age_ms, bool) or not isinstance(self.max_age_ms, int) or self.max_age_ms < 0:
            raise ValueError(f"wifi.max_age_ms: expected milliseconds >= 0, got {self.max_age_ms!r}")

    @classmethod
    def from_dict(cls, data: Any) -> WifiConfig:
        """From a YAML mapping; unknown keys are one clear error."""
        if not isinstance(data, Mapping):
            raise ValueError(f"wifi: expected a mapping, got {data!r}")
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"wifi: unknown key {unknown[0]!r} (expected some of {', '.join(sorted(known))})")
        return cls(**dict(data))

    @property
    def ap_ids(self) -> list[str]:
        return list(self.access_points)

    def command(self) -> list[str]:
        return [self.iw, "dev", self.interface, "scan", *(["dump"] if self.mode == "dump" else [])]


def _is_bssid(text: str) -> bool:
    return re.fullmatch(r"(?:[0-9A-Fa-f]{2}:){5}[0-9A-Fa-f]{2}", text) is not None


def match_access_points(bss: list[Bss], config: WifiConfig) -> dict[str, float | None]:
    """The configured access points' RSSI (dBm) in one scan; None where not seen (or too stale)."""
    out: dict[str, float | None] = {}
    for ap, target in config.access_points.items():
        best: float | None = None
        for b in bss:
            if b.signal_dbm is None:
                continue
            if config.mode == "dump" and b.last_seen_ms is not None and b.last_seen_ms > config.max_age_ms:
                continue
            hit = b.ssid == target[5:] if target.startswith("ssid:") else b.bssid == target.lower()
            if hit and (best is None or b.signal_dbm > best):
                best = b.signal_dbm
        out[ap] = best
    return out


Runner = Callable[[list[str], float], str]


def run_command(args: list[str], timeout_s: float) -> str:
    """Run ``args`` and return its stdout; a failure is a RuntimeError with one line."""
    try:
        done = subprocess.run(args, capture_output=True, text=True, timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired:
        raise RuntimeError(f"{' '.join(args)}: no answer in {timeout_s:g} s") from None
    except OSError as exc:
        raise RuntimeError(f"{args[0]}: cannot run it ({exc.strerror or exc}); install the 'iw' package") from None
    if done.returncode != 0:
        why = (done.stderr or done.stdout).strip().splitlines()
        raise RuntimeError(f"{' '.join(args)}: exit {done.returncode}: {why[0][:120] if why else 'no message'}")
    return done.stdout


@dataclass
class WifiCounters:
    scans: int = 0  # scans that gave readings
    failed: int = 0  # commands that failed, timed out or printed nothing usable
    skipped: int = 0  # BSS blocks or lines that could not be read
    last_error: str = ""


class WifiSource:
    """The newest ``window`` scans of the configured access points, from ``iw``.

    ``poll()`` runs one scan in the caller's thread; ``start()`` (or ``with``)
    runs a thread that polls every ``period_s``. Nothing raises out of either:
    failures are counted in ``counters`` and logged.
    """

    def __init__(self, config: WifiConfig, runner: Runner | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.config = config
        self.counters = WifiCounters()
        self._run = runner or run_command
        self._clock = clock
        self._rows: deque[tuple[float, list[float]]] = deque(maxlen=config.window)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def poll(self) -> dict[str, float | None] | None:
        """One scan: the access points' RSSI (None where unseen), or None when the scan failed."""
        try:
            text = self._run(self.config.command(), float(self.config.timeout_s))
            parsed = parse_iw_scan(text)
        except Exception as exc:  # a runner or a decode failure must never stop the robot's loop
            self._fail(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
            return None
        with self._lock:
            self.counters.skipped += parsed.skipped
        if parsed.problems:
            log.debug("wifi scan: skipped %d: %s", parsed.skipped, "; ".join(parsed.problems))
        if not parsed.bss:
            self._fail(f"{' '.join(self.config.command())}: no BSS in the output"
                       + (f" ({parsed.problems[0]})" if parsed.problems else ""))
            return None
        row = match_access_points(parsed.bss, self.config)
        values = [math.nan if (v := row[ap]) is None else float(v) for ap in self.config.ap_ids]
        with self._lock:
            self._rows.append((self._clock(), values))
            self.counters.scans += 1
        return row

    def _fail(self, why: str) -> None:
        with self._lock:
            self.counters.failed += 1
            first = self.counters.failed == 1
            self.counters.last_error = why
        (log.warning if first else log.debug)("wifi scan failed: %s", why)

    def window(self, ap_ids: list[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(times (W,), rssi (A, W) dBm): the last ``window`` scans, oldest first, NaN-padded at the start.

        ``ap_ids`` picks and orders the rows (a positioner's order); ids not configured are all NaN.
        """
        ids = ap_ids if ap_ids is not None else self.config.ap_ids
        w = self.config.window
        times = np.full(w, np.nan)
        rssi = np.full((len(ids), w), np.nan, np.float32)
        with self._lock:
            rows = list(self._rows)
        index = {ap: i for i, ap in enumerate(self.config.ap_ids)}
        for k, (t, values) in enumerate(rows, start=w - len(rows)):
            times[k] = t
            for j, ap in enumerate(ids):
                if ap in index:
                    rssi[j, k] = values[index[ap]]
        return times, rssi

    def start(self) -> WifiSource:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="wifi-scan", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.config.timeout_s + 1.0)
            self._thread = None

    def _loop(self) -> None:
        while not self._stop.is_set():
            t0 = self._clock()
            self.poll()
            self._stop.wait(max(0.0, self.config.period_s - (self._clock() - t0)))

    def __enter__(self) -> WifiSource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --- the window dataset format ---------------------------------------------------------------

WINDOW_ARRAYS = {"rssi_dbm": 3, "t_s": 2, "xy": 2, "hallway": 1, "along_m": 1, "block": 1}


class WifiDataError(ValueError):
    """A window dataset that cannot be read; the message names the file and field."""


@dataclass
class RssiWindows:
    """N windows of RSSI with the ground truth at each window's last scan."""

    rssi_dbm: np.ndarray  # (N, A, W) float32 dBm, NaN = not seen
    t_s: np.ndarray  # (N, W) float32 scan times, seconds relative to the last scan (<= 0)
    xy: np.ndarray  # (N, 2) float32 metres, the robot at the last scan
    hallway: np.ndarray  # (N,) int16 directed hallway walked there (its polyline runs to the intersection centres)
    along_m: np.ndarray  # (N,) float32 metres along that directed hallway
    block: np.ndarray  # (N,) int32 paper B block (-1 where none)
    manifest: dict  # format, version, map, map_hash, access_points, window, period_s, ...

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def ap_ids(self) -> list[str]:
        return [a["id"] for a in self.manifest["access_points"]]


def write_windows(out: str | Path, windows: RssiWindows) -> Path:
    """Write DIR/windows.npz and DIR/manifest.json, each atomically (manifest last)."""
    out = Path(out)
    _check_windows(windows, str(out))
    out.mkdir(parents=True, exist_ok=True)
    with atomic.target(out / "windows.npz", suffix=".npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **{k: getattr(windows, k) for k in WINDOW_ARRAYS})
    manifest = {**windows.manifest, "format": WINDOWS_FORMAT, "version": WINDOWS_VERSION, "n": len(windows)}
    atomic.write_json(out / "manifest.json", manifest)
    return out


def read_windows(path: str | Path) -> RssiWindows:
    """Read and validate a window dataset folder; raises WifiDataError naming what is wrong."""
    path = Path(path)
    try:
        manifest = json.loads((path / "manifest.json").read_text())
    except FileNotFoundError:
        raise WifiDataError(f"{path}: no manifest.json (make one with: hallnav dataset wifi --out {path})") from None
    except ValueError as exc:
        raise WifiDataError(f"{path}/manifest.json: not JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != WINDOWS_FORMAT:
        raise WifiDataError(f"{path}/manifest.json: not a WiFi window dataset (format {WINDOWS_FORMAT!r})")
    if manifest.get("version") != WINDOWS_VERSION:
        raise WifiDataError(f"{path}/manifest.json: version {manifest.get('version')!r}, "
                            f"this reader knows {WINDOWS_VERSION}")
    try:
        with np.load(path / "windows.npz", allow_pickle=False) as z:
            arrays = {k: z[k] for k in WINDOW_ARRAYS}
    except FileNotFoundError:
        raise WifiDataError(f"{path}: no windows.npz") from None
    except KeyError as exc:
        raise WifiDataError(f"{path}/windows.npz: no array {exc.args[0]}") from None
    except Exception as exc:  # numpy raises several types for a damaged zip
        raise WifiDataError(f"{path}/windows.npz: unreadable ({type(exc).__name__})") from None
    windows = RssiWindows(manifest=manifest, **arrays)
    _check_windows(windows, str(path))
    return windows


def _check_windows(w: RssiWindows, where: str) -> None:
    for name, ndim in WINDOW_ARRAYS.items():
        if getattr(w, name).ndim != ndim:
            raise WifiDataError(f"{where}: {name} has {getattr(w, name).ndim} dimensions, expected {ndim}")
    n, a, width = w.rssi_dbm.shape
    aps = w.manifest.get("access_points")
    if not isinstance(aps, list) or len(aps) != a or not all(isinstance(x, dict) and "id" in x for x in aps):
        raise WifiDataError(f"{where}: manifest access_points do not match the {a} RSSI rows")
    if w.manifest.get("window") != width:
        raise WifiDataError(f"{where}: manifest window {w.manifest.get('window')!r}, the arrays have {width}")
    shapes = {"t_s": (n, width), "xy": (n, 2), "hallway": (n,), "along_m": (n,), "block": (n,)}
    for name, shape in shapes.items():
        if getattr(w, name).shape != shape:
            raise WifiDataError(f"{where}: {name} has shape {getattr(w, name).shape}, expected {shape}")
    finite = w.rssi_dbm[np.isfinite(w.rssi_dbm)]
    if finite.size and (finite.min() < SIGNAL_RANGE_DBM[0] or finite.max() > SIGNAL_RANGE_DBM[1]):
        raise WifiDataError(f"{where}: RSSI outside {SIGNAL_RANGE_DBM} dBm")
    if not np.all(np.isfinite(w.xy)):
        raise WifiDataError(f"{where}: xy has non-finite positions")


# --- the positioner ----------------------------------------------------------------------------

MISSING_DBM = -100.0  # what an unseen access point reads as in the network's input
RSSI_OFFSET_DBM = -100.0  # input scaling: (dBm - offset) / scale, so -100..-50 dBm maps to 0..1
RSSI_SCALE_DB = 50.0


def _conv1d_relu(x: np.ndarray, weight: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """Valid 1-D convolution as torch's Conv1d computes it, then ReLU: (N, C, L) → (N, O, L - K + 1)."""
    windows = np.lib.stride_tricks.sliding_window_view(x, weight.shape[2], axis=2)  # (N, C, L', K)
    return np.maximum(np.einsum("nclk,ock->nol", windows, weight, optimize=True) + bias[None, :, None], 0.0)


class WifiPositioner:
    """Paper B's 1D-CNN on the robot: an RSSI window (A, W) in dBm → the robot's (x, y) in metres.

    The network is small enough (two convolutions and three dense layers) that plain numpy runs it in
    well under a millisecond; its weights and metadata are one ``.npz`` (``hallnav train-wifi`` writes
    ``models/wifi.npz`` beside the ``.pt``), tested to agree with torch.
    """

    LAYERS = ("conv1", "conv2", "fc1", "fc2", "head")

    def __init__(self, path: Path, meta: dict, weights: dict[str, np.ndarray]):
        self.path = path
        self.meta = meta
        self.ap_ids: list[str] = list(meta["ap_ids"])
        self.window: int = int(meta["window"])
        self._w = weights
        self._centre = np.asarray(meta["xy_centre"], np.float32)
        self._scale = np.asarray(meta["xy_scale"], np.float32)

    @classmethod
    def load(cls, path: str | Path, expect_map_hash: str | None = None) -> WifiPositioner:
        """Open ``models/wifi.npz``; raises ModelError with one line naming what is wrong."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: np.asarray(z[k]) for k in z.files}
        except FileNotFoundError:
            raise ModelError(f"{path}: WiFi model not found (train one with: hallnav train-wifi)") from None
        except Exception as exc:  # numpy raises several types for a damaged zip
            raise ModelError(f"{path}: not a readable WiFi model ({type(exc).__name__})") from None
        try:
            meta = json.loads(arrays.pop("meta").tobytes().decode())
        except (KeyError, ValueError):
            meta = None
        if not isinstance(meta, dict) or meta.get("format") != WIFI_MODEL_FORMAT \
                or not isinstance(meta.get("ap_ids"), list) or not isinstance(meta.get("window"), int):
            raise ModelError(f"{path}: not a hallnav WiFi model (format {WIFI_MODEL_FORMAT!r})")
        if expect_map_hash is not None and meta.get("map_hash") != expect_map_hash:
            raise ModelError(f"{path}: WiFi model trained for map {meta.get('map')!r} (hash {meta.get('map_hash')}), "
                             f"the map in use has hash {expect_map_hash}")
        a, w = len(meta["ap_ids"]), meta["window"]
        shapes = {"conv1.weight": (32, a, 3), "conv2.weight": (64, 32, 3), "fc1.weight": (60, 64 * (w - 4)),
                  "fc2.weight": (10, 60), "head.weight": (2, 10)}
        for name, shape in shapes.items():
            bias = name.replace("weight", "bias")
            if name not in arrays or arrays[name].shape != shape or arrays.get(bias, np.zeros(0)).shape != shape[:1]:
                raise ModelError(f"{path}: weights {name} missing or not {shape} for {a} access points, window {w}")
        return cls(path, meta, {k: v.astype(np.float32) for k, v in arrays.items()})

    def locate_batch(self, rssi: np.ndarray) -> np.ndarray:
        """(N, A, W) dBm (NaN = not seen) → (N, 2) metres."""
        dbm = np.asarray(rssi, np.float32)
        if dbm.ndim != 3 or dbm.shape[1:] != (len(self.ap_ids), self.window):
            raise ModelError(f"RSSI window has shape {dbm.shape}, expected (N, {len(self.ap_ids)}, {self.window}) "
                             f"for access points {self.ap_ids}")
        w = self._w
        x = ((np.where(np.isnan(dbm), MISSING_DBM, dbm) - RSSI_OFFSET_DBM) / RSSI_SCALE_DB).astype(np.float32)
        x = _conv1d_relu(x, w["conv1.weight"], w["conv1.bias"])
        x = _conv1d_relu(x, w["conv2.weight"], w["conv2.bias"]).reshape(len(x), -1)
        x = np.maximum(x @ w["fc1.weight"].T + w["fc1.bias"], 0.0)
        x = np.maximum(x @ w["fc2.weight"].T + w["fc2.bias"], 0.0)
        return (x @ w["head.weight"].T + w["head.bias"]) * self._scale + self._centre

    def locate(self, rssi: np.ndarray) -> tuple[float, float] | None:
        """(x, y) metres from one (A, W) window, or None when no access point was seen in it at all."""
        rssi = np.asarray(rssi, np.float32)
        if rssi.ndim == 2 and not np.isfinite(rssi).any():
            return None
        x, y = self.locate_batch(rssi[None])[0]
        return float(x), float(y)
