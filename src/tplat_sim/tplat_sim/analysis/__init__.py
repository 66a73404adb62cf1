"""Offline analyses of the thesis' models: bistability (sec. 4.2), dynamics, RDEA comparison (sec. 3.1.5)."""
