"""Guiding a person (paper B): walkable distances in steps, named obstacles, spoken announcements.

    steps     the floor ahead, left and right and the nearest named obstacle, in 40 cm steps (pure)
    announce  what to say and when: priorities, de-duplication, a minimum interval (pure)
    voice     espeak-ng on the robot's speaker, or into WAV files
    stage     the loop's guide stage: the three together, the guide mode's walking pace, mute
"""
