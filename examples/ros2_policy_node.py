"""A ROS 2 node driving a TurtleBot3 with an exported darcjax policy: LaserScan + Odometry in, Twist out.

    ros2 run ... python examples/ros2_policy_node.py --ros-args -p goal_x:=2.0 -p goal_y:=0.5
    ros2 run ... python examples/ros2_policy_node.py --ros-args -p policy:=exported/NAME -p goal_x:=2.0

The ``policy`` parameter is an export folder or the name of a policy shipped with darcjax; by default the
shipped ``general`` policy (trained on the layout mix; darcjax/policies/general/README.md).

Topics: ``/scan`` (sensor_msgs/LaserScan), ``/odom`` (nav_msgs/Odometry), ``/cmd_vel`` (geometry_msgs/Twist).
The goal is given in the odometry frame (parameters ``goal_x``, ``goal_y``, m). Every ``control_dt`` of the
export (0.1 s by default) the node builds the simulator's observation from the latest scan and pose, runs the
policy (torch runtime only), applies the simulator's wheel envelope and acceleration limit, and publishes
the command; within the training goal radius it stops, and on a malformed scan or pose (a NaN or infinite
field, which the runtime refuses with ValueError) it publishes a stop.

Everything but the ROS plumbing is :class:`PolicyController`, importable without rclpy (tests use it).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from darcjax.deploy import load_policy

try:  # only the node needs ROS; the logic below is usable and tested without it
    import rclpy
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from sensor_msgs.msg import LaserScan
except ImportError:
    rclpy = None


DEFAULT_POLICY = "general"  # the policy shipped with darcjax (darcjax/policies/general)


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad) of a quaternion (the rotation about z of a planar robot)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def goal_in_robot_frame(goal_xy: ArrayLike, robot_xy: ArrayLike, robot_yaw: float) -> np.ndarray:
    """(2,) m: a goal given in the odometry frame, seen from the robot (x forward, y left)."""
    dx, dy = np.asarray(goal_xy, np.float64) - np.asarray(robot_xy, np.float64)
    c, s = math.cos(robot_yaw), math.sin(robot_yaw)
    return np.array([c * dx + s * dy, -s * dx + c * dy])


@dataclass
class Step:
    """One control step's result: the command to publish, the observation used, whether the goal is reached."""

    v: float
    w: float
    obs: np.ndarray
    reached: bool


class PolicyController:
    """The node's logic: scan + pose -> observation -> policy -> limited (v, w).

    The observation's v and w are the command sent last step, as in the simulator (which observes the command
    it applied, not a measured velocity). Call :meth:`set_goal` for each new goal: it restarts from rest.
    """

    def __init__(self, policy_path: str, goal_xy: ArrayLike, goal_radius: float | None = None) -> None:
        self.policy = load_policy(policy_path)
        self.limiter = self.policy.limiter()
        env = self.policy.spec.training.get("env", {})
        self.goal_radius = goal_radius if goal_radius is not None else float(env.get("goal_radius", 0.5))
        self.set_goal(goal_xy)

    def set_goal(self, goal_xy: ArrayLike) -> None:
        self.goal = np.asarray(goal_xy, np.float64)
        self.limiter.reset()

    def step(
        self,
        ranges: ArrayLike,
        angle_min: float,
        angle_increment: float,
        range_min: float,
        range_max: float,
        robot_xy: ArrayLike,
        robot_yaw: float,
    ) -> Step:
        """The command for one control period from a LaserScan's fields and the odometry pose (m, rad)."""
        goal = goal_in_robot_frame(self.goal, robot_xy, robot_yaw)
        v_prev, w_prev = (float(c) for c in self.limiter.previous)
        obs = self.policy.observation(
            ranges, angle_min, angle_increment, range_min, range_max, goal, v_prev, w_prev
        )
        if np.hypot(*goal) < self.goal_radius:
            self.limiter.reset()
            return Step(0.0, 0.0, obs, True)
        v, w = self.limiter(self.policy.act(obs))
        return Step(float(v), float(w), obs, False)


if rclpy is not None:

    class PolicyNode(Node):
        """/scan + /odom -> /cmd_vel at the export's control period."""

        def __init__(self) -> None:
            super().__init__("darcjax_policy")
            path = self.declare_parameter("policy", DEFAULT_POLICY).value
            goal = (self.declare_parameter("goal_x", 1.0).value, self.declare_parameter("goal_y", 0.0).value)
            self.controller = PolicyController(path, goal)
            self.scan: LaserScan | None = None
            self.pose: tuple[float, float, float] | None = None
            self.create_subscription(LaserScan, "scan", self.on_scan, 10)
            self.create_subscription(Odometry, "odom", self.on_odom, 10)
            self.cmd = self.create_publisher(Twist, "cmd_vel", 10)
            self.create_timer(self.controller.policy.spec.limits.control_dt, self.on_timer)

        def on_scan(self, msg: LaserScan) -> None:
            self.scan = msg

        def on_odom(self, msg: Odometry) -> None:
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            self.pose = (p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w))

        def on_timer(self) -> None:
            if self.scan is None or self.pose is None:
                return
            s = self.scan
            twist = Twist()  # zero: what is sent when the inputs are malformed
            try:
                out = self.controller.step(
                    s.ranges,
                    s.angle_min,
                    s.angle_increment,
                    s.range_min,
                    s.range_max,
                    self.pose[:2],
                    self.pose[2],
                )
            except ValueError as e:  # a malformed scan or pose (NaN, inf, wrong sizes): stop, never guess
                self.controller.limiter.reset()
                self.cmd.publish(twist)
                self.get_logger().warning(f"stopping: {e}", throttle_duration_sec=1.0)
                return
            twist.linear.x, twist.angular.z = out.v, out.w
            self.cmd.publish(twist)
            if out.reached:
                self.get_logger().info("goal reached", once=True)


def main() -> int:
    """Run the node until shut down; without ROS 2 say so on one line and return 1 (nothing to run)."""
    if rclpy is None:
        print(
            "examples/ros2_policy_node.py needs ROS 2 (rclpy, with geometry_msgs, nav_msgs and sensor_msgs): "
            "source a ROS 2 installation and run it again",
            file=sys.stderr,
        )
        return 1
    rclpy.init()
    node = PolicyNode()
    try:
        rclpy.spin(node)
    finally:
        node.cmd.publish(Twist())  # stop the robot on the way out
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
