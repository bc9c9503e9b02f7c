"""The only ROS glue (docs/architecture.md §1): interface, conversions, parameters, diagnostics,
runner, recorder, client.

Everything that touches rclpy, message types or QoS lives here or in
``nodes/`` and ``tools/``; the algorithm layers below never import it.
"""
