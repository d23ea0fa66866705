"""Built-in termination rules: ``detection`` (POMP) and ``prob`` (PD)."""
