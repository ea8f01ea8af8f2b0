"""Off-robot viewers of the fleet: the web dashboard and the Foxglove live view."""
