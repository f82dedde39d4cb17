"""Built-in depth samplers."""
