"""``edge.guide``: guide mode's settings (deploy/config/edge.yaml documents each)."""

from __future__ import annotations

from dataclasses import dataclass

from hallnav.shared.config import non_negative, positive

VOICES = ("none", "espeak", "wav")


@dataclass
class GuideConfig:
    """Guide mode (paper B): walking pace, walkable distances in steps, spoken announcements.

    ``voice``: ``espeak`` speaks on the robot's speaker with espeak-ng, ``wav`` writes each
    line to ``wav_dir`` instead, ``none`` only publishes them (hallnav/<r>/guide/announce)."""

    enabled: bool = False
    walking_speed_mps: float = 0.45  # paper B's guide robot; caps route following and teleop
    step_m: float = 0.4  # paper B's step
    half_width_m: float = 0.3  # a walking person's half width: the corridor a distance is measured in
    side_deg: float = 45.0  # "left" and "right": this far either side of the heading
    max_range_m: float = 8.0
    voice: str = "none"
    wav_dir: str = ""
    espeak_voice: str = "en"
    words_per_min: int = 160
    muted: bool = False
    min_interval_s: float = 1.5  # between two announcements (a stop does not wait)
    repeat_s: float = 8.0  # the same words are not said again within this
    change_steps: int = 2  # a distance is news when it changed by this many steps
    obstacle_steps: int = 8  # obstacles nearer than this are announced
    turn_notice_steps: int = 8  # "turning left in 5 steps" from this near
    # The walkable floor's end and the named obstacles stop the robot too (safety's "walkable" rule);
    # the driveable boundary stays the primary source. False: they are only spoken.
    safety_source: bool = True

    def __post_init__(self) -> None:
        for name in ("walking_speed_mps", "step_m", "half_width_m", "side_deg", "max_range_m", "words_per_min",
                     "repeat_s"):
            positive(name, getattr(self, name))
        non_negative("min_interval_s", self.min_interval_s)
        if not 0 < self.side_deg < 90:
            raise ValueError(f"side_deg must be between 0 and 90, got {self.side_deg}")
        if self.voice not in VOICES:
            raise ValueError(f"voice must be one of {', '.join(VOICES)}, got {self.voice!r}")
        if self.voice == "wav" and not self.wav_dir:
            raise ValueError("voice: wav needs wav_dir, the folder the WAV files go to")
        for name in ("change_steps", "obstacle_steps", "turn_notice_steps"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
