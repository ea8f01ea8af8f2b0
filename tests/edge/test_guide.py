"""Guide mode: distances in steps, the announcer's rules, the espeak-ng voice, and a closed loop in the sim.

The closed loop drives the default building's route to the lab (two turns' worth of hallways, people
and furniture about) with ground-truth perception and the voice writing WAV files: the announcements
come in order, each one's file is real speech, nothing is said twice within its interval, and the
robot keeps to the walking pace.
"""

from __future__ import annotations

import math
import shutil
import wave

import numpy as np
import pytest

from hallnav.edge import config as C
from hallnav.edge.guide import announce as A
from hallnav.edge.guide.steps import NamedObstacle, step_distances, to_steps
from hallnav.shared import messages as M

ESPEAK = shutil.which("espeak-ng")
needs_espeak = pytest.mark.skipif(ESPEAK is None, reason="espeak-ng not installed (Debian: apt-get install "
                                  "espeak-ng; ./run setup installs it as root)")


def hallway_scan(width: float = 3.0, end_m: float = 6.0, n: int = 64, hfov_deg: float = 130.0) -> np.ndarray:
    """Boundary points of a straight hallway ``width`` wide ending in a wall ``end_m`` ahead (robot frame)."""
    out = []
    for b in np.radians(np.linspace(-hfov_deg / 2, hfov_deg / 2, n)):
        c, s = math.cos(b), math.sin(b)
        r = min(end_m / c if c > 1e-6 else math.inf, (width / 2) / abs(s) if abs(s) > 1e-6 else math.inf, 8.0)
        out.append((r * c, r * s))
    return np.array(out)


# -- steps -----------------------------------------------------------------------------------------

def test_steps_ahead_left_and_right_of_a_hallway():
    steps = step_distances(hallway_scan(width=3.0, end_m=6.0), np.zeros((0, 2)), (), camera_x_m=0.2)
    # ahead: the end wall 6 m from the robot, 5.8 m from the camera -> 14 whole steps of 0.4 m
    assert steps.ahead == to_steps(5.8, 0.4) == 14
    # 45 degrees to the side, a 0.3 m half-wide corridor meets the side wall (1.5 m away) within ~1.9 m
    assert 3 <= steps.left <= 5 and steps.left == steps.right
    assert steps.obstacle is None


def test_a_chair_ahead_is_named_with_its_side_and_steps_and_shortens_the_floor():
    scan = hallway_scan()
    chair = np.array([2.2, 0.1])
    k = np.argmin(np.abs(np.arctan2(scan[:, 1], scan[:, 0]) - math.atan2(chair[1], chair[0])))
    scan[k - 1:k + 2] = chair   # the boundary ends at the chair in its columns
    steps = step_distances(scan, np.zeros((0, 2)), (NamedObstacle("chair", *chair),), camera_x_m=0.2)
    assert (steps.obstacle, steps.obstacle_side, steps.obstacle_steps) == ("chair", "ahead", 5)
    assert steps.ahead == 5   # 2.0 m to the chair from the camera; 14 steps without it


def test_an_object_hidden_behind_a_wall_is_not_announced():
    scan = hallway_scan(width=3.0, end_m=3.0)
    hidden = NamedObstacle("person", 5.0, 0.0)    # beyond the end wall at 3 m
    beside = NamedObstacle("table", 1.0, 1.45)    # at the left wall: the boundary agrees
    steps = step_distances(scan, np.zeros((0, 2)), (hidden, beside), camera_x_m=0.2)
    assert steps.obstacle == "table" and steps.obstacle_side == "left"


# -- the announcer -----------------------------------------------------------------------------------

def test_the_most_urgent_line_goes_first_and_a_stop_does_not_wait():
    ann = A.Announcer(min_interval_s=2.0, repeat_s=10.0)
    ann.offer(A.progress_line("going to the lab"), 0.0)
    ann.offer(A.distance_line("ahead", 9), 0.0)
    ann.offer(A.turn_line("left", 3), 0.0)
    assert ann.next(0.0).kind == "turn"
    ann.offer(A.stop_line("something is in the way"), 0.5)
    assert ann.next(0.5).text == "stop, something is in the way"        # inside the interval: a stop goes
    assert ann.next(1.0) is None                                         # the others wait for the interval
    ann.offer(A.distance_line("ahead", 8), 1.0)
    assert ann.next(2.6).text == "the safe distance ahead is 8 steps"   # the newer distance replaced the older
    assert ann.next(3.0) is None
    assert ann.next(4.7).text == "going to the lab"                      # the least urgent, last
    assert ann.next(9.0) is None


def test_a_distance_waiting_too_long_is_dropped():
    ann = A.Announcer(min_interval_s=2.0)
    ann.offer(A.turn_line("left", 3), 0.0)
    ann.offer(A.distance_line("ahead", 9), 0.0)
    assert ann.next(0.0).kind == "turn"
    assert ann.next(2.0 + A.STALE_S["distance"]) is None                # no longer true when its turn came


def test_lines_are_not_repeated_within_repeat_s_and_stale_ones_are_dropped():
    ann = A.Announcer(min_interval_s=0.0, repeat_s=8.0)
    ann.offer(A.distance_line("ahead", 9), 0.0)
    assert ann.next(0.0).steps == 9
    ann.offer(A.distance_line("ahead", 9), 3.0)
    assert ann.next(3.0) is None
    ann.offer(A.distance_line("ahead", 9), 8.5)
    assert ann.next(8.5).steps == 9


def test_the_floor_is_offered_only_when_it_changes():
    ann = A.Announcer(min_interval_s=0.0, repeat_s=0.001, change_steps=2)
    base = step_distances(hallway_scan(end_m=6.0), np.zeros((0, 2)), ())
    said = []
    # 14, 14, 14, 13, 9, 9 steps ahead: news is a change of 2 steps and a quarter of the distance
    for t, end in enumerate([6.0, 6.0, 5.9, 5.5, 4.0, 4.0]):
        ann.offer_steps(step_distances(hallway_scan(end_m=end), np.zeros((0, 2)), ()), float(t))
        while (line := ann.next(float(t))) is not None:
            said.append(line.text)
    ahead = [s for s in said if "ahead" in s]
    assert ahead == [f"the safe distance ahead is {base.ahead} steps", "the safe distance ahead is 9 steps"]


def test_an_announcement_s_priority_is_its_kind_s():
    line = M.Announcement(robot="r1", t_ns=1, seq=1, text="stop", kind="stop", priority=0)
    assert M.Announcement.from_json(line.to_json()) == line
    with pytest.raises(M.DecodeError, match="priority"):
        M.Announcement.from_json(line.to_json().replace('"priority":0', '"priority":3'))


# -- the voice ---------------------------------------------------------------------------------------

def speech_rms(path) -> float:
    with wave.open(str(path)) as w:
        assert w.getsampwidth() == 2 and w.getnframes() > 0.3 * w.getframerate(), path
        samples = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(float)
    return float(np.sqrt(np.mean(samples ** 2)))


@needs_espeak
def test_the_voice_writes_whole_wav_files_of_speech(tmp_path):
    from hallnav.edge.guide.voice import EspeakVoice
    voice = EspeakVoice(wav_dir=tmp_path)
    for seq, (kind, text) in enumerate([("distance", "the safe distance ahead is 9 steps"),
                                        ("obstacle", "the chair on the right is 3 steps away")], 1):
        voice.say(M.Announcement(robot="r1", t_ns=seq, seq=seq, text=text, kind=kind,
                                 priority=M.ANNOUNCE_KINDS.index(kind)))
    voice.close()
    files = sorted(tmp_path.iterdir())
    assert [f.name for f in files] == ["000001-distance.wav", "000002-obstacle.wav"]
    assert all(speech_rms(f) > 300 for f in files)


def test_a_missing_espeak_is_one_line_naming_the_package(tmp_path):
    from hallnav.edge.guide.voice import EspeakVoice, VoiceError
    with pytest.raises(VoiceError, match="apt-get install espeak-ng"):
        EspeakVoice(program="espeak-ng-not-here")


def test_guide_config_names_its_bad_values():
    with pytest.raises(ValueError, match="voice must be one of none, espeak, wav"):
        C.GuideConfig(voice="loud")
    with pytest.raises(ValueError, match="wav_dir"):
        C.GuideConfig(voice="wav")


# -- closed loop --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def lab_run(tmp_path_factory):
    """The route to the lab in guide mode with the WAV voice; (announcements with loop times, loop, wav dir)."""
    import hallnav.sim  # noqa: F401  (registers the simulator behind the sim camera and body)
    from hallnav.edge.build import make_parts
    from hallnav.edge.loop import EdgeLoop, ListOutbox
    from hallnav.shared.mapfile import load_map
    from hallnav.shared.paths import shipped
    from hallnav.sim.evaluate import route_steps
    from hallnav.sim.simulation import make_sim

    wav = tmp_path_factory.mktemp("voice")
    map_ = load_map(shipped("deploy/maps/default.yaml"))
    cfg = C.load_edge_config(None, {"perception": {"type": "sim_oracle"},
                                    "guide": {"enabled": True, "voice": "wav" if ESPEAK else "none",
                                              "wav_dir": str(wav)},
                                    "sim": {"pedestrians": 4, "furniture": 6}})
    sim = make_sim(cfg, map_, start=(1, 0.3), seed=3)
    parts = make_parts(cfg, map_, sim=sim)

    class Timed(ListOutbox):
        def announce(self, msg):
            super().announce(msg)
            self.times.append(loop.now())

    out = Timed(keep_predictions=True)
    out.times = []
    loop = EdgeLoop(cfg, map_, parts.camera, parts.source, parts.drive, out, lockstep=True, voice=parts.voice)
    lab = map_.places["lab"]
    loop.submit_command(M.Command(robot="r1", kind="route", id="1", mission="m1", map=map_.hash,
                                  steps=tuple(route_steps(map_, 1, lab.hallway, lab.at))))
    speeds, arrived = [], False
    for _ in range(2000):
        r = loop.step()
        speeds.append(r.v)
        if any(kind == "arrived" for kind, _ in r.events):
            arrived = True
            break
    for _ in range(30):
        loop.step()
    loop.close()
    return out, cfg, speeds, arrived, wav


def test_the_guided_route_announces_in_order_and_never_floods(lab_run):
    out, cfg, speeds, arrived, _ = lab_run
    assert arrived
    lines = out.announcements
    texts = [a.text for a in lines]
    assert [a.seq for a in lines] == list(range(1, len(lines) + 1))
    assert texts.index("going to the lab") < texts.index("turning left now") < texts.index("arrived at the lab")
    assert any(t.startswith("turning left in ") for t in texts[:texts.index("turning left now")])
    assert any(a.kind == "distance" for a in lines) and any(a.kind == "obstacle" for a in lines)
    times = out.times
    for i in range(1, len(lines)):
        if lines[i].kind != "stop":
            assert times[i] - times[i - 1] >= cfg.guide.min_interval_s - 1e-9, (lines[i - 1], lines[i])
    last: dict[str, float] = {}
    for a, t in zip(lines, times):
        assert t - last.get(a.text, -math.inf) >= cfg.guide.repeat_s, f"{a.text!r} repeated within repeat_s"
        last[a.text] = t
    assert len(out.guides) > 100 and all(g.step_m == 0.4 for g in out.guides)
    assert max(speeds) <= cfg.guide.walking_speed_mps + 1e-9


@needs_espeak
def test_every_announcement_of_the_guided_route_is_a_wav_file_of_speech(lab_run):
    out, _, _, _, wav = lab_run
    files = sorted(wav.glob("*.wav"))
    assert [f.name for f in files] == [f"{a.seq:06d}-{a.kind}.wav" for a in out.announcements]
    assert all(speech_rms(f) > 300 for f in files)
    assert not list(wav.glob(".*"))   # no half-written file left
