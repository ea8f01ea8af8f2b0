"""The simulated world: geometry from a map, renderer, pedestrians, robot body, labelled datasets."""
