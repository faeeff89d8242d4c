"""The scenario layer: a YAML scenario file read into typed dataclasses
(Drake's ``yaml_load_typed``), validated, and built into a Drake Diagram of
the simulated plant and the core's controller. Above the core, below the
analysis, hardware and command layers."""
