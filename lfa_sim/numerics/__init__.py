"""Compiled integrators, each for the tier it suits.

* :mod:`.radau`: Radau IIA of order 5, the inertial tiers (stiff, sharp slips);
* :mod:`.rodas`: RODAS4, a Rosenbrock method, the inertial tiers' second method;
* :mod:`.hybrid`: the reduced tier with a regularised law, inertial and slow-manifold phases;
* :mod:`.dopri`: DOPRI5 for the quasistatic tier, stick and slip located as events;
* :mod:`.ros2` and :mod:`.sprung_ros2`: ROS2, allocation-free, for the instrument's tick loop;
* :mod:`.kernels`: the right-hand sides and Jacobians of each tier; :mod:`.toolbox` and
  :mod:`.tableaus`: the linear algebra, error norms and coefficients they share;
* :mod:`.reference`: a tight scipy solve, the independent reference of the tests and benches.
"""
