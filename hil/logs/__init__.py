"""What the rig does with a recorded bus log: replay its ECU inputs through a fresh ECU
(a regression diff) and calibrate the plant's vehicle model from it."""
