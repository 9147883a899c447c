"""
Force control of valve-manipulated hydraulic actuators (Yamamoto and Kikuuwe).

The core modules (``hydraulics``, ``controller``, ...) are plain Python/numpy and import no ROS;
``nodes`` and ``tools`` hold the rclpy adapters and command-line entry points.
"""

__version__ = '0.1.0'
