"""The world shared by both engines: fields, robot bodies and the sensor model (docs/spec.md §3)."""
