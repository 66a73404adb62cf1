"""Built-in parameter files (Tables B.1, B.2)."""
