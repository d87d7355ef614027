"""Compiled integrators: a stiff Rosenbrock method for the inertial tiers and an
explicit Runge-Kutta method with exact stick/slip events for the quasistatic tier."""
