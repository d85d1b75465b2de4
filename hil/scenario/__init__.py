"""Scenario files: the TOML schema and loader (:mod:`hil.scenario.schema`), the fault specs
(:mod:`hil.scenario.faults`) and the built-in scenarios (``builtin/*.toml``)."""
