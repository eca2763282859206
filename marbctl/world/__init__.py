"""The world shared by both engines: fields, robot bodies and the sensor model (MODEL.md §3)."""
