"""The world the ECU drives in: host vehicle, powertrain, brakes, lateral motion, traffic,
driver and sensors; :class:`hil.plant.simulation.Simulation` steps them together. Pure: no
bus, no clock, no files."""
