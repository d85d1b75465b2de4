"""The live panel: a page on 127.0.0.1 that shows the car and the bus and drives the rig."""
