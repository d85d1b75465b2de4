"""How a run is judged: the expectation kinds and their checks over trace rows. Pure."""
