"""Estimators: actuator-level (capacitance RLS, length maps) and, later, system-level (EKF)."""
