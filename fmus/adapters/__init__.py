"""pythonfmu adapters: thin FMI shells over plant_model and controller (no model maths)."""
