"""`declare`: a parameter with a descriptor (description, range, read-only), so that `ros2 param describe`
shows what it is and `ros2 param set` on one that cannot change at runtime is refused instead of
reporting success."""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

_BIG = 2**62


def declare(node, name: str, default, description: str, *, read_only: bool = True, low=None, high=None):
    """Declare `name` and return its value. read_only (the default): the value is used at start-up only.
    low/high: inclusive range, checked by rclpy for the command line's value and every later set."""
    d = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None or high is not None:
        if isinstance(default, bool) or not isinstance(default, (int, float)):
            raise TypeError(f"{name}: a range needs a numeric parameter")
        if isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(-_BIG if low is None else low),
                                            to_value=int(_BIG if high is None else high), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(-1e300 if low is None else low),
                                                         to_value=float(1e300 if high is None else high), step=0.0)]
    return node.declare_parameter(name, default, d).value
